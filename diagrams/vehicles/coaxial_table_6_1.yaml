# Coaxial helicopter of the thesis's Chapter 6 (A. Roza, 2012): Table 6.1 "Physical
# Parameters" (p. 76), as the shipped Figure 6.3 scenario uses them
# (diagrams/thesis/fig6_3_coaxial_hil.yaml: every number below is copied from it exactly).
# Table 6.1 also lists the rotors' transverse inertias Jrxx = Jryy = 2e-5 kg m^2, which the
# model (se3drake/blocks/vehicle/coaxial_helicopter.py) does not use.  No drag is published for this vehicle.
# The actuator block is the full model of Section 6.2 as Figure 6.3's scenario runs it; a
# scenario that wants another reading (moving_mass_law: self_consistent, rotor_model:
# quasi_steady) writes its own actuator block, which replaces this one whole.
# Use it with `vehicle: coaxial_table_6_1` (se3drake.scenarios.vehicles).
vehicle:
  mass: 2.5306                # kg, total M = body 2.0306 + moving mass 0.5 (Table 6.1)
  inertia:                    # kg m^2, Table 6.1: Jxx 33e-4, Jxy -7e-6, Jxz 1e-5, Jyy 34e-4, Jyz 7e-6, Jzz 183e-5
    - [0.0033, -0.000007, 0.00001]     # Table 6.1 (Jxx, Jxy, Jxz)
    - [-0.000007, 0.0034, 0.000007]    # Table 6.1 (Jxy, Jyy, Jyz)
    - [0.00001, 0.000007, 0.00183]     # Table 6.1 (Jxz, Jyz, Jzz)
  gravity: 9.81               # m/s^2; the thesis gives no value; standard gravity 9.80665 rounded, as every shipped scenario
actuator: !CoaxialHelicopter
  body_mass: 2.0306           # kg, Table 6.1 (m = 2.0306 Kg)
  moving_mass: 0.5            # kg, Table 6.1 (moving mass m = 0.5 Kg)
  rotor_inertia: 0.00004      # kg m^2, Table 6.1 (Jrzz = 4e-5)
  thrust_coefficient: 0.00031 # N s^2; NOT in the thesis: se3drake's choice (se3drake/blocks/vehicle/coaxial_helicopter.py doc): about 7 N m of motor torque per rotor at hover, as Figure 6.6 shows 6 to 8 N m
  drag_coefficient: 0.000175  # N m s^2; NOT in the thesis: se3drake's choice, as thrust_coefficient (c = gamma/b = 1.77 1/m, hover 200 rad/s)
  K5: 0.1                     # N m s, rotor speed-loop gain: a controller gain of Table 6.3 (p. 77), not a physical parameter
  moving_mass_law: printed     # the printed law of Section 6.1 (no M/m), the reading of the Figure 6.3 scenario
  rotor_gyroscopic: true      # Section 6.2's full model (what the controller neglects)
  reaction_force: true        # Section 6.2's full model: the moving mass's reaction on the body
