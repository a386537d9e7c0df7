# Triangle formation, leader-follower (se3drake.blocks.formation.law, issue 14).
#
# What: three vehicles fly to a triangle around the point (0, 0, -2) (2 m up; z is down).
# Vehicle 0 is the leader (pinned: it alone sees the target) and starts upside down
# (R = diag(1, -1, -1)); vehicles 1 and 2 listen to the leader only (a unit-weight tree,
# the case where the global cascade argument of se3drake/blocks/formation/law.py applies).  The team
# is mixed: ModifiedTrace on rotation matrices (0), QuaternionPD on a quaternion plant (1),
# LeeGeometric (2): each keeps its own attitude extraction and tracker.
#
# Gains: the formation law is (5.1) with the thesis's Table 5.2 levels (M1 = 2, M2 = 5 < g)
# and K1 = 1, K2 = 1.5: M1 < M2/2 (Section 5.1), g - M23 = 4.81 > 0 (Theorem 4.3.1 (i)).
# L + B = [[1,0,0],[-1,1,0],[-1,0,1]] has the single eigenvalue 1 (real: Ren's condition
# is Re > 0), so per axis the linearised formation is s^2 + (K2 + K1/K2) s + K1 =
# s^2 + 2.1667 s + 1 (poles -0.667, -1.5).  K2 = 1.5 rather than Table 5.2's 1 keeps those
# roots distinct: with K2 = 1 the double root -1 on top of the graph's repeated eigenvalue
# makes a defective spectrum that an eigen-decomposition resolves only to ~eps^(1/4).
# Attitude gains: the thesis's Section 5.4.1 (KR = 200, KOmega = 8) and the defaults.
#
# Run:  se3drake simulate diagrams/formation/triangle_leader_follower.yaml --out out/triangle
#       se3drake linearize diagrams/formation/triangle_leader_follower.yaml --out out/triangle_lin
name: triangle_leader_follower
description: "Three vehicles (mixed trackers) form a triangle; the leader starts upside down."
vehicles:
  - vehicle: {mass: 2.0, inertia: [[1.1, 0.0, 0.0], [0.0, 1.25, 0.0], [0.0, 0.0, 0.9]]}
    initial:
      position: [1.0, 2.0, 0.0]
      attitude: [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]   # upside down
      angular_velocity: [0.1, 0.0, 0.0]
    offset: [0.0, 0.0, 0.0]
    extraction: !RotationExtraction {}
    tracker: !ModifiedTrace {KR: 200.0, KOmega: 8.0}
  - vehicle: {mass: 1.6, inertia: [[0.8, 0.0, 0.0], [0.0, 1.3, 0.0], [0.0, 0.0, 1.05]],
              representation: quaternion}
    initial: {position: [-4.0, 0.5, -1.0], velocity: [1.0, 0.0, 0.0]}
    offset: [-1.5, 1.2, 0.0]
    extraction: !QuaternionExtraction {}
    tracker: !QuaternionPD {}
  - vehicle: {mass: 2.4, inertia: [[1.2, 0.0, 0.0], [0.0, 0.95, 0.0], [0.0, 0.0, 1.4]]}
    initial: {position: [0.0, -4.0, -3.0], euler: [0.3, 0.2, 0.0]}
    offset: [-1.5, -1.2, 0.0]
    extraction: !RotationExtraction {}
    tracker: !LeeGeometric {}
graph: {kind: leader_follower, leader: 0, edges: [[1, 0], [2, 0]]}
formation: {M1: [2.0, 2.0, 2.0], M2: [5.0, 5.0, 5.0], K1: [1.0, 1.0, 1.0], K2: [1.5, 1.5, 1.5]}
target: {position: [0.0, 0.0, -2.0]}
simulation: {duration: 20.0, accuracy: 1.0e-4, max_step: 0.05}
