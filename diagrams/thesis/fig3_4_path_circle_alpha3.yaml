# Thesis Figure 3.4: path following by feedback linearisation, case 1 (alpha = 3 m/s).
# Table 3.1: h1 = x1^2 + x2^2 - r^2 (r = 10 m), h2 = x3 - 20, h3 = mu . v - alpha, h4 = psi.
# Table 3.2: m = 2 kg, J = 1.2416 I kg m^2.  Section 3.3 initial state: zeta = m g,
# zeta_dot = 0, x = (0, 10, 20), v = (-1, 0, 0), (phi, theta, psi) = (pi/8, pi/8, pi/2).
# The thesis gives no gains; ours are the closed-loop poles below (1/s), per output chain.
# alpha = 3 satisfies Remark 3.2.1 (alpha^2 / r = 0.9 < g).
# The path block also takes expression profiles of x (numbers, x1 x2 x3, pi, + - * / **,
# sin cos tan exp sqrt atan2 tanh abs) in place of speed / yaw, e.g.
#   alpha_expr: "3 + 0.5*sin(atan2(x2, x1))"   beta_expr: "0.3*cos(atan2(x2, x1))"
# Run: se3drake simulate diagrams/thesis/fig3_4_path_circle_alpha3.yaml --out out/fig3_4
name: fig3_4_path_circle_alpha3
description: "Thesis Figure 3.4: circle r = 10 m at x3 = 20 m, speed alpha = 3 m/s, yaw 0."
vehicle:
  mass: 2.0
  inertia: [1.2416, 1.2416, 1.2416]
  gravity: 9.81
path: !HorizontalCircle
  radius: 10.0
  height: 20.0
  center: [0.0, 0.0]
  speed: 3.0
  yaw: 0.0
poles:
  path: [-1.0, -1.5, -2.0, -2.5]
  speed: [-1.0, -1.5, -2.0]
  yaw: [-2.0, -3.0]
initial:
  position: [0.0, 10.0, 20.0]
  velocity: [-1.0, 0.0, 0.0]
  euler: [0.39269908169872414, 0.39269908169872414, 1.5707963267948966]
  angular_velocity: [0.0, 0.0, 0.0]
  zeta: 19.62
  zeta_dot: 0.0
simulation:
  duration: 60.0
  integrator: runge_kutta3
  accuracy: 1.0e-6
  max_step: 0.1
  log_period: 0.05
