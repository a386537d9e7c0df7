# Quadrotor with its rotor dynamics in the loop (thesis Section 2.2, pp. 20-21): the
# tracker's u_d = (u1, tau) is allocated to four motor torques (inverse steady-state
# mixing, then the rotor-speed loop of Chapter 6's form, gain k_speed), and the
# rotor speeds Omega_r1..4 are states of the actuator.  Figure 5.2-style loop
# (nested saturation (5.1) + rotation-matrix tracker (5.3)) from a displaced,
# upright start to a hover target 1 m up.  Table 5.1's vehicle (m = 2 kg,
# J = 1.2416 I kg m^2); the tracker's gains are lowered to the rotors' torque
# authority at hover thrust (|u2|, |u3| <= d m g / 2 = 2.45 N m, |u4| <= m g / c = 0.33 N m);
# the translational levels are Table 6.3's (M1j = 1, M2j = 3).  The rotors start at
# their hover speeds (404 rad/s).
# Run: se3drake simulate diagrams/quadrotor_hover.yaml --out out/quadrotor_hover
name: quadrotor_hover
description: "Quadrotor with rotor-speed dynamics and mixing (Section 2.2): displaced upright start to a hover 1 m up."
vehicle:
  mass: 2.0
  inertia: [[1.2416, 0.0, 0.0], [0.0, 1.2416, 0.0], [0.0, 0.0, 1.2416]]
  gravity: 9.81
  representation: rotation_matrix
initial:
  position: [1.5, -1.0, 0.0]
  velocity: [0.0, 0.0, 0.0]
  attitude: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
  angular_velocity: [0.0, 0.0, 0.0]
target_position: [0.0, 0.0, -1.0]
translational: !NestedSaturation
  M1: [1.0, 1.0, 1.0]
  M2: [3.0, 3.0, 3.0]
  K1: [1.0, 1.0, 1.0]
  K2: [1.0, 1.0, 1.0]
extraction: !RotationExtraction
  heading: !ConstantHeading
    direction: [1.0, 0.0, 0.0]
tracker: !ModifiedTrace
  KR: 5.0
  KOmega: 5.0
  a: [0.9, 1.0, 1.1]
actuator: !Quadrotor
  gamma: 3.0e-05
  b: 5.0e-07
  I_rz: 6.0e-05
  d: 0.25
  k_speed: 0.005
  max_motor_torque: 0.25
  gyroscopic: false
simulation:
  duration: 12.0
  integrator: runge_kutta3
  accuracy: 1.0e-4
  max_step: 0.1
  log_period: 0.01
