# The thesis vehicle (Table 5.1, 2 kg) whose controller believes it weighs 2.4 kg (a 20 %
# mass mismatch), with integral action in the translational stage
# (se3drake.blocks.control.integral_saturation.IntegralNestedSaturation).
#
# The mismatch is a constant vertical acceleration the law does not model: with rho = m_c/m
# = 1.2 the hover thrust m_c g is too large by (m/m_c - 1) g = -1.635 m/s^2 (controller's units).
#  * Today's (5.1) with Table 5.2's gains settles where its position term supplies it:
#    e3 = (M1/K1) atanh((M2/M1) atanh(1.635/M2)) = 2.50 m above the target (simulated, with
#    translational: !NestedSaturation {} in this file: 2.50 m, tests/test_integral_action.py).
#  * Here the integral holds it with no offset: z3* = M23 atanh(1.635/M23) = 1.68 < MI3 = 2.6,
#    inside the integral's authority M23 tanh(MI3/M23) = 2.45 m/s^2.  The vertical levels are
#    raised to have that room (M13 = 2.8 < M23/2 = 3, M23 = 6 < g, MI3 < M13); the horizontal
#    axes keep Table 5.2.  |T_d| stays inside (5.1)'s bound for every integrator state:
#    T_d3 <= -m_c (g - M23) < 0.
#  * Linearised at the target (a = rho sigma2'(z3*) = 1.11 on the vertical axis, 1.2 on the
#    others): lambda^3 + 2a lambda^2 + a (1 + KI) lambda + a KI, stable whatever KI (a >= 1/2).
# Simulated (30 s): final position error below 1e-5 m (tests/test_integral_action.py
#  requires < 1e-3 m).
# Run: se3drake simulate design/thesis_mass_mismatch_integral --out out/thesis_mass_mismatch_integral
name: thesis_mass_mismatch_integral
description: "Thesis vehicle with a 20 % mass mismatch (the controller believes 2.4 kg): integral action removes the 2.5 m offset of (5.1)."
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
controller_model:
  mass: 2.4
translational: !IntegralNestedSaturation
  M1: [2.0, 2.0, 2.8]
  M2: [5.0, 5.0, 6.0]
  K1: [1.0, 1.0, 1.0]
  K2: [1.0, 1.0, 1.0]
  KI: [0.5, 0.5, 1.0]
  MI: [1.0, 1.0, 2.6]
extraction: !RotationExtraction
  heading: !ConstantHeading
    direction: [1.0, 0.0, 0.0]
# Section 5.4.1: (5.3) with K_R = 200, K_Omega = 8, a = (0.9, 1, 1.1).
tracker: !ModifiedTrace
  KR: 200.0
  KOmega: 8.0
  a: [0.9, 1.0, 1.1]
simulation:
  duration: 30.0
  integrator: runge_kutta3
  accuracy: 1.0e-4
  max_step: 0.1
  log_period: 0.0
