# Crazyflie 2.0 (diagrams/vehicles/crazyflie.yaml) with its rotor dynamics in a 3 m/s wind along x,
# from hover_crazyflie's start (1, -1, 0) m to a hover 1 m up, with integral action
# (se3drake.blocks.control.integral_saturation.IntegralNestedSaturation) and a drag-aware feed-forward.
#
# The wind's rotor drag at rest is d_x w = 6.23e-3 N s/m x 3 m/s = 0.0187 N, 0.69 m/s^2 on 27 g.
#  * Today's (5.1) with hover_crazyflie's gains (M1 = 1, M2 = 3, K1 = 4, K2 = 2) holds it with
#    an offset: simulated, 0.369 m downwind after 16 s, 0.355 m after 60 s (0.220 m with the
#    drag-aware feed-forward below: the law then asks for the force itself, not kappa times it).
#  * Integral action (same levels and gains, KI = 4, MI = 0.9 < M1): linearised at hover
#    lambda^3 + 4 lambda^2 + (4 + KI/2) lambda + KI = (lambda + 2)(lambda^2 + 2 lambda + 2); it
#    holds up to M2 tanh(MI/M2) = 0.87 m/s^2 with no offset, z* = 3 atanh(0.69/3) = 0.70.
#    |T_d| stays inside hover_crazyflie's bound 0.364 N (under the rotors' 0.45 N) for every
#    integrator state: z is inside sigma2.  `se3drake linearize`: asymptotically stable, spectral
#    abscissa -0.886 1/s (the wind removed: hover in still air; the rotor lag and the drag's
#    damping move the designed poles).
#  * Without the drag-aware feed-forward (no controller_model.drag) the jet differentiates a
#    model without drag: at rest the model accelerates at the drag force over m, Omega_d is
#    not zero and the attitude settles off R_d, so the law must ask kappa times the force;
#    with these soft attitude gains that pushes z past MI (the leak acts): simulated offset
#    0.023 m.  With it: 3.2e-5 m after 16 s (this file), 3e-15 m after 60 s.
# Run: se3drake simulate design/crazyflie_wind_integral --out out/crazyflie_wind_integral
name: crazyflie_wind_integral
description: "Crazyflie 2.0 with its rotors in a 3 m/s wind: integral action and a drag-aware feed-forward remove the offset (0.36 m with (5.1))."
vehicle: crazyflie              # diagrams/vehicles/crazyflie.yaml: mass, inertia, rotors (every number sourced there)
initial:
  position: [1.0, -1.0, 0.0]
  velocity: [0.0, 0.0, 0.0]
  attitude: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
  angular_velocity: [0.0, 0.0, 0.0]
target_position: [0.0, 0.0, -1.0]
translational: !IntegralNestedSaturation
  M1: [1.0, 1.0, 1.0]
  M2: [3.0, 3.0, 3.0]
  K1: [4.0, 4.0, 4.0]
  K2: [2.0, 2.0, 2.0]
  KI: [4.0, 4.0, 4.0]
  MI: [0.9, 0.9, 0.9]
extraction: !RotationExtraction
  heading: !ConstantHeading
    direction: [1.0, 0.0, 0.0]
tracker: !ModifiedTrace
  KR: 1.87e-3
  KOmega: 4.0e-4
  a: [0.9, 1.0, 1.1]
simulation:
  duration: 16.0
  integrator: runge_kutta3
  accuracy: 1.0e-4
  max_step: 0.05
  log_period: 0.01
wind: !ConstantWind {velocity: [3.0, 0.0, 0.0]}
# The controller's drag model: the vehicle file's rotor drag (the same coefficients as the
# plant's here; they may differ).  The translational jet differentiates the model with it,
# reading the wind, so at rest in the wind Omega_d = 0 and the law asks for the drag force
# itself (kappa = 1).
controller_model:
  drag:
    rotor_drag: [6.2295e-03, 6.2295e-03, 6.9982e-03]
    thrust_scaled: true
