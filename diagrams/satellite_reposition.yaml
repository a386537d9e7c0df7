# Satellite-type vehicle (thesis Section 2.2, p. 20): a thruster along -z_b and three
# reaction wheels; the tracker's u_d = (u1, tau) is allocated to the thrust and the
# wheel torques (identity, with limits: thrust in [0, 10] N, |tau_wi| <= 2 N m, wheel
# momentum |h_wi| <= 5 N m s).  The wheels' momenta h_w are actuator states, and
# their gyroscopic torque -Omega x h_w acts on the body (the allocation cancels it).
# The thesis's framework needs a constant acceleration g e3 with g > M23 > 0
# (condition (i) of Theorem 4.3.1: in g = 0, T_d = 0 at the target and the attitude
# extraction is undefined), so the vehicle repositions in lunar gravity
# (1.62 m/s^2) with the nested saturation's levels below it (M2j = 0.8, M1j = 0.3).
# Table 5.1's vehicle (m = 2 kg, J = 1.2416 I kg m^2); upright start, moves 2.4 m.
# Started at rest with h_w = 0, body and wheels keep J Omega + h_w = 0 throughout.
# `se3drake linearize` reports "marginal": the three wheel momenta are a conserved
# quantity (three zero eigenvalues; momentum dumping is not modelled), the 12 others
# are stable.
# Run: se3drake simulate diagrams/satellite_reposition.yaml --out out/satellite_reposition
name: satellite_reposition
description: "Satellite (thruster + three reaction wheels, Section 2.2) moving to a new position in lunar gravity."
vehicle:
  mass: 2.0
  inertia: [[1.2416, 0.0, 0.0], [0.0, 1.2416, 0.0], [0.0, 0.0, 1.2416]]
  gravity: 1.62
  representation: rotation_matrix
initial:
  position: [0.0, 0.0, 0.0]
  velocity: [0.0, 0.0, 0.0]
  attitude: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
  angular_velocity: [0.0, 0.0, 0.0]
target_position: [2.0, 1.0, -1.0]
translational: !NestedSaturation
  M1: [0.3, 0.3, 0.3]
  M2: [0.8, 0.8, 0.8]
  K1: [1.0, 1.0, 1.0]
  K2: [1.0, 1.0, 1.0]
extraction: !RotationExtraction
  heading: !ConstantHeading
    direction: [1.0, 0.0, 0.0]
tracker: !ModifiedTrace
  KR: 5.0
  KOmega: 5.0
  a: [0.9, 1.0, 1.1]
actuator: !Satellite
  max_thrust: 10.0
  max_wheel_torque: 2.0
  max_wheel_momentum: 5.0
  gyroscopic: true
simulation:
  duration: 20.0
  integrator: runge_kutta3
  accuracy: 1.0e-4
  max_step: 0.1
  log_period: 0.01
