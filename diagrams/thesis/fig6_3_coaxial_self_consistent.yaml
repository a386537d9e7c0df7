# Chapter 6 coaxial helicopter with the self-consistent moving-mass law (with M/m): the same gains and 0.2 s delay are NOT stable.
# Table 6.1: body 2.0306 kg + moving mass 0.5 kg (total M = 2.5306 kg), the full inertia matrix,
# rotor inertia Jrzz = 4e-5 kg m^2.  Table 6.2: reference (-5, -5, -5) m from the origin.
# Table 6.3: nested saturation M1j = 1, M2j = 3, K1 = K2 = 0.2 (the n_ij = 1 of the table are the
# slopes of sigma_ij at 0, as in (5.1) with sigma_ij(s) = M_ij tanh(s/M_ij)); K3 = K4 = 0.017; K5 = 0.1.
# Section 6.3: the moving mass follows its command as a sample-and-hold (h = 0.03 s, d = 0.2 s).
# Full model of Section 6.2 (what the controller neglects): moving-mass reaction force and rotor
# gyroscopic torque are on.  Rotor constants (not in the thesis): 7.0 N m per rotor at hover.
# Moving-mass law SELF-CONSISTENT with the model (r = -(M/m) tau2/|T_d|, (M/m) tau1/|T_d|): it
# realises the torque the attitude controller asks for, and with Table 6.3's K3 = K4 = 0.017 the
# 0.2 s moving-mass delay destabilises the loop (roll/pitch oscillation grows, the vehicle falls).
# See analysis/thesis_reproduction.md (Chapter 6) and se3drake delay-margin for the margin.
# Run: se3drake simulate diagrams/thesis/fig6_3_coaxial_self_consistent.yaml --out out/fig6_3_coaxial_self_consistent
name: fig6_3_coaxial_self_consistent
description: "Chapter 6 coaxial helicopter with the self-consistent moving-mass law (with M/m): the same gains and 0.2 s delay are NOT stable."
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
  moving_mass_law: self_consistent
  rotor_gyroscopic: true
  reaction_force: true
sample_and_hold:
  period: 0.03
  delay: 0.2
  channels: [rx, ry]
simulation:
  duration: 6.0
  integrator: runge_kutta3
  accuracy: 0.0001
  max_step: 0.03
  log_period: 0.01
