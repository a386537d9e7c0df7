# Thesis Figures 6.4-6.5 (measured against actual attitude and rate): the Figure 6.3 loop with the
# HIL run's sensing: a noisy, biased rate gyro and a noisy attitude sensor through the complementary
# filter (4.9), whose estimate (R_hat, Omega_hat) feeds the translational stage and the Euler tracker.
# Noise bounds and bias are ours (the thesis gives none): attitude 0.005 rad, gyro 0.01 rad/s, bias
# (0.01, -0.01, 0.005) rad/s, held every 10 ms; filter k_P = 2, k_I = 1 (as in Figures 5.7-5.12).
# runge_kutta3: with noise events every 10 ms the implicit radau3 re-factorises at every event and
# is slower here. Measured (se3drake reproduce): 60 s took 180 s of wall time on the 2-core
# machine of 2026-12-12 and 788 s on the slower one of 2026-12-16.
# Everything else as diagrams/thesis/fig6_3_coaxial_hil.yaml (the printed moving-mass law).
# Run: se3drake simulate diagrams/thesis/fig6_4_coaxial_hil_filter.yaml --out out/fig6_4_coaxial_hil_filter
name: fig6_4_coaxial_hil_filter
description: "Thesis Figures 6.4-6.5: the Figure 6.3 coaxial loop with noisy, biased sensors through the complementary filter."
vehicle:
  mass: 2.5306
  inertia: [[0.0033, -0.000007, 0.00001], [-0.000007, 0.0034, 0.000007], [0.00001, 0.000007, 0.00183]]
  gravity: 9.81
  representation: euler
initial:
  position: [0.0, 0.0, 0.0]
  velocity: [0.0, 0.0, 0.0]
  attitude: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
  angular_velocity: [0.0, 0.0, 0.0]
target_position: [-5.0, -5.0, -5.0]
translational: !NestedSaturation
  M1: [1.0, 1.0, 1.0]
  M2: [3.0, 3.0, 3.0]
  K1: [0.2, 0.2, 0.2]
  K2: [0.2, 0.2, 0.2]
extraction: !EulerExtraction
  yaw: 0.0
tracker: !EulerTracker
  K3: 0.017
  K4: 0.017
actuator: !CoaxialHelicopter
  body_mass: 2.0306
  moving_mass: 0.5
  rotor_inertia: 0.00004
  thrust_coefficient: 0.00031
  drag_coefficient: 0.000175
  K5: 0.1
  moving_mass_law: printed
  rotor_gyroscopic: true
  reaction_force: true
sample_and_hold:
  period: 0.03
  delay: 0.2
  channels: [rx, ry]
simulation:
  duration: 60.0
  integrator: runge_kutta3
  accuracy: 0.0001
  max_step: 0.03
  log_period: 0.01
sensors:
  attitude_noise: 0.005
  gyro_noise: 0.01
  gyro_bias: [0.01, -0.01, 0.005]
  period: 0.01
estimator: !ComplementaryFilter
  kP: 2.0
  kI: 1.0
  form: direct
  initial_perturbation: [0.0, 0.0, 0.0]
  initial_bias: [0.0, 0.0, 0.0]
