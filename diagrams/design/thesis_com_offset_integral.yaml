# The thesis vehicle (Table 5.1, 2 kg, J = 1.2416 I) whose centre of mass is 2 cm forward and
# 3 cm to the right of where the rotors' thrust acts (r_cm = (0.02, 0.03, 0) m, body frame),
# with integral action in the attitude tracker
# (se3drake.blocks.control.attitude_integral.AttitudeIntegral).
#
# The thrust line misses the mass centre: a body torque delta = u1 r_cm x e3 the controller
# does not model, at hover delta* = m g (r_cm2, -r_cm1, 0) = (0.5886, -0.3924, 0) N m
# (se3drake.blocks.environment.com_offset).
#  * Today's tracker (5.3) with Section 5.4.1's gains settles where its spring supplies delta:
#    the attitude error about body axis j is asin(delta_j / (K_R ebar_j)), ebar = (2.1, 2.0, 1.9)
#    (1.40e-3 and 0.98e-3 rad), and the tilted thrust leaves a position offset of about
#    g theta / K1 = 1.7 cm (simulated without the integral key: tests/test_attitude_integral.py).
#  * Here the integral holds it with no offset: zeta* = MI atanh(delta*/MI) = (0.606, -0.398, 0)
#    N m, inside the no-leak range |zeta| <= 2 MI; the integral torque stays below MI = 2 N m per
#    axis for every state (MI < K_R ebar_j = 420, 400, 380 N m, the stabilizer's largest
#    restoring torques), and the held limit is MI tanh(2) = 1.93 N m per axis.
#  * Linearised at the target: per axis J s^3 + K_Omega s^2 + (K + S KI) s + S KI c K / K_R,
#    S = 1 - (delta/MI)^2; the integral's real poles near -1.5 1/s, the rest as (5.3)'s.
# Run: se3drake simulate design/thesis_com_offset_integral --out out/thesis_com_offset_integral
name: thesis_com_offset_integral
description: "Thesis vehicle with its centre of mass 3.6 cm off the thrust line: the attitude tracker's integral removes the attitude and position offsets of (5.3)."
vehicle:
  mass: 2.0
  inertia: [[1.2416, 0.0, 0.0], [0.0, 1.2416, 0.0], [0.0, 0.0, 1.2416]]
  gravity: 9.81
  representation: rotation_matrix
initial:
  position: [1.0, 1.0, 1.0]
  velocity: [0.0, 0.0, 0.0]
  attitude: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
  angular_velocity: [0.0, 0.0, 0.0]
target_position: [0.0, 0.0, 0.0]
com_offset:
  offset: [0.02, 0.03, 0.0]
# Table 5.2: (5.1) with M1 = 2, M2 = 5, K1 = K2 = 1.
translational: !NestedSaturation
  M1: [2.0, 2.0, 2.0]
  M2: [5.0, 5.0, 5.0]
  K1: [1.0, 1.0, 1.0]
  K2: [1.0, 1.0, 1.0]
extraction: !RotationExtraction
  heading: !ConstantHeading
    direction: [1.0, 0.0, 0.0]
# Section 5.4.1: (5.3) with K_R = 200, K_Omega = 8, a = (0.9, 1, 1.1), and the integral.
tracker: !ModifiedTrace
  KR: 200.0
  KOmega: 8.0
  a: [0.9, 1.0, 1.1]
  integral:
    KI: 100.0
    MI: [2.0, 2.0, 2.0]
    c: 4.0
simulation:
  duration: 30.0
  integrator: runge_kutta3
  accuracy: 1.0e-4
  max_step: 0.1
  log_period: 0.0
