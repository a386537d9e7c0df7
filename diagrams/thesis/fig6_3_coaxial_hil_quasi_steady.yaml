# Thesis Figure 6.3 (fig6_3_coaxial_hil.yaml) with QUASI-STEADY ROTORS: a modelling choice, not the thesis's.
# Everything as in diagrams/thesis/fig6_3_coaxial_hil.yaml (Tables 6.1-6.3, printed moving-mass law,
# moving-mass sample-and-hold h = 0.03 s, d = 0.2 s, reaction force and rotor gyroscopic torque on),
# except rotor_model: quasi_steady.  The rotor speeds are then not states: each is the steady state
# of the full model's rotor law J_rz dOmega/dt = tau - b Omega^2 for the applied motor torque,
# Omega = sqrt(max(tau, 0)/b), and the speed loop (K5) sits at its algebraic solution tau = b Omegabar^2
# (se3drake/blocks/vehicle/coaxial_helicopter.py).  This removes the rotor pole near -4250 1/s that makes the full
# loop stiff (two states fewer); trajectory.csv keeps the Omega_t, Omega_b columns (derived signals).
# Measured over the 60 s on a shared 2-core machine (position error against 1e-10 references;
# wall time of the integration, diagram backend / compiled backend median of 7 runs):
#   max |x_full - x_quasi_steady| = 8.6e-5 m between the two models (both runge_kutta5 at 1e-10), at t = 1.0 s;
#   fig6_3_coaxial_hil.yaml, radau3 at 1e-4:  7730 steps, error 5.3e-4 m, 42-57 s / 2.9 s.
#   This file at the same accuracy 1e-4:  runge_kutta5  7382 steps, 1.7e-4 m, 43 s / 1.9 s;
#   runge_kutta3 11500 steps, 7.7e-4 m, 33-36 s / 1.5 s;  radau3 7659 steps, 5.4e-4 m, 53-64 s / 2.7 s;
#   bogacki_shampine3 7385 steps, 7.0e-3 m;  runge_kutta2 (fixed step) 7378 steps, 2.1e-2 m;
#   radau1 9468 steps, 1.4e-2 m;  implicit_euler 7411 steps, 1.1e-2 m.
# runge_kutta5 is chosen: the fastest scheme at the scenario's accuracy that is at least as accurate as
# the full model's file (runge_kutta3 is about 20 % faster, but its error is 1.45 times the full
# file's; at accuracy 5e-5 it gives 2.8e-4 m in 13463 steps, 38 s / 2.0 s).  Its steps are at the
# floor set by the events (7378 with a fixed-step scheme: logging every 0.01 s and the hold's events),
# so the fifth order costs no extra steps; with the rotor pole gone the fastest mode left is the
# servo's (-100 1/s), well inside its stability region, and there are no Jacobians to form.  (With the
# full rotors, explicit runge_kutta3 needs 101246 steps: the stiffness this option removes.)
# Backends: with runge_kutta5 and the hold's events the Python-block diagram's cached result differs
# from its uncached one by about 3e-6 relative (tests/test_compiled.py); the compiled loop (default)
# equals the uncached diagram.  The difference is far below the accuracy asked.
# Run: se3drake simulate diagrams/thesis/fig6_3_coaxial_hil_quasi_steady.yaml --out out/fig6_3_coaxial_hil_quasi_steady
name: fig6_3_coaxial_hil_quasi_steady
description: "Thesis Figure 6.3 with quasi-steady rotors (Omega = sqrt(tau/b), no rotor-speed states): coaxial helicopter, hardware-in-the-loop run (Chapter 6), printed moving-mass law, 0.2 s moving-mass delay."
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
# Section 6.1: Phibar(T_d) with psibar = 0 (sign of phibar corrected, see se3drake/blocks/control/euler_attitude.py).
extraction: !EulerExtraction
  yaw: 0.0
# Section 6.1: the Lyapunov attitude controller of [26], Table 6.3.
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
  rotor_model: quasi_steady
sample_and_hold:
  period: 0.03
  delay: 0.2
  channels: [rx, ry]
simulation:
  duration: 60.0
  integrator: runge_kutta5
  accuracy: 0.0001
  max_step: 0.03
  log_period: 0.01
