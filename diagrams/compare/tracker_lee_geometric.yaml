# Comparison (Lee-Leok-McClamroch 2010 geometric tracker, same gains); starts as thesis Figure 5.2 (upside down at (1, 1, 1)).
# Thesis Section 5.4: x0 = (1, 1, 1) m, v0 = 0, target xbar = 0; Table 5.1 (m = 2 kg,
# J = 1.2416 I kg m^2); Table 5.2 (M1j = 2, M2j = 5, K1 = K2 = I).
# Run: se3drake compare diagrams/compare/tracker_*.yaml (or translational_*.yaml); tables in analysis/compare/
name: tracker_lee_geometric
description: "Lee-Leok-McClamroch 2010 geometric tracker, same gains"
vehicle:
  mass: 2.0
  inertia: [[1.2416, 0.0, 0.0], [0.0, 1.2416, 0.0], [0.0, 0.0, 1.2416]]
  gravity: 9.81
  representation: rotation_matrix
initial:
  position: [1.0, 1.0, 1.0]
  velocity: [0.0, 0.0, 0.0]
  attitude: [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]
  angular_velocity: [0.0, 0.0, 0.0]
target_position: [0.0, 0.0, 0.0]
translational: !NestedSaturation
  M1: [2.0, 2.0, 2.0]
  M2: [5.0, 5.0, 5.0]
  K1: [1.0, 1.0, 1.0]
  K2: [1.0, 1.0, 1.0]
# Case 2: desired heading b1d = (1, 0, 0), the initial heading.
extraction: !RotationExtraction
  heading: !ConstantHeading
    direction: [1.0, 0.0, 0.0]
# Lee, Leok and McClamroch (2010): projected thrust, e_R / e_Omega feedback, k_R = 200, k_Omega = 8.
tracker: !LeeGeometric
  KR: 200.0
  KOmega: 8.0
simulation:
  duration: 20.0
  integrator: runge_kutta3
  accuracy: 1.0e-4
  max_step: 0.1
  log_period: 0.0
