# Thesis vehicle of Chapter 5 (A. Roza, "Motion control of rigid bodies in SE(3)", University
# of Toronto, 2012): Table 5.1 "Physical Parameters" (p. 57), the same numbers as Table 3.2.
# The thesis's simulations apply (u1, tau) directly, so there is no actuator block; the shipped
# scenarios (diagrams/thesis/fig5_*.yaml) hold these numbers written out.
# Use it with `vehicle: thesis_table_5_1` (se3drake.scenarios.vehicles).
vehicle:
  mass: 2.0                   # kg, Table 5.1 (m = 2 Kg)
  inertia:                    # kg m^2, Table 5.1: Ix = Iy = Iz = 1.2416; Table 3.2: products 0
    - [1.2416, 0.0, 0.0]      # Table 5.1 / Table 3.2
    - [0.0, 1.2416, 0.0]      # Table 5.1 / Table 3.2
    - [0.0, 0.0, 1.2416]      # Table 5.1 / Table 3.2
  gravity: 9.81               # m/s^2; the thesis gives no value; standard gravity 9.80665 rounded, as se3drake.core.geometry.STANDARD_GRAVITY and every shipped scenario
