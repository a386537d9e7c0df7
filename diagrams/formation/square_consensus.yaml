# Square formation by leaderless consensus with a rendezvous point (se3drake.blocks.formation.law).
#
# What: four identical vehicles (Table 5.1: m = 2 kg, J = 1.2416 I) start spread out at
# random attitudes and form a 2 m x 2 m square centred 3 m up (x_d = (0, 0, -3), z down).
# Undirected ring 0-1-2-3-0 (symmetric: true); nobody is a leader: every vehicle is
# pinned with the small kappa = 0.5 (Graph.consensus), so L + kappa I is nonsingular and
# the team meets at the target.  The attitudes are fixed in the file: drawn once, uniform
# on SO(3), with se3drake.studies.montecarlo_sampling.uniform_quaternion and numpy default_rng(20141),
# vehicles 0..3 in order (quaternions, scalar first: [0.513, -0.454, -0.655, -0.317],
# [-0.040, -0.639, 0.761, 0.100], [-0.103, -0.578, 0.608, 0.534], [0.661, 0.720, 0.211, 0.001]);
# vehicles 1 and 2 start nearly upside down (R33 = -0.98, -0.41).
#
# Gains: Table 5.2 levels (M1 = 2, M2 = 5) with K1 = 1, K2 = 1.5 (Section 5.1's conditions
# and g - M23 > 0 hold).  L + kappa I has the eigenvalues 0.5, 2.5, 2.5, 4.5 (real: Ren's
# condition is Re > 0); the slowest formation poles are s^2 + 2.1667 (0.5) s + 0.5,
# -0.54 +- 0.45j: a time constant of about 1.8 s, hence the 30 s run.  Attitude gains:
# Section 5.4.1 (KR = 200, KOmega = 8).
#
# The file uses count/template/overrides: one template entry, the per-vehicle initial
# states and offsets as overrides.
#
# Run:  se3drake simulate diagrams/formation/square_consensus.yaml --out out/square
#       se3drake montecarlo diagrams/formation/square_consensus.yaml --samples 20 --out out/square_mc
name: square_consensus
description: "Four vehicles at random attitudes reach a square by consensus (ring graph, kappa pinning)."
count: 4
template:
  vehicle: {mass: 2.0, inertia: [[1.2416, 0.0, 0.0], [0.0, 1.2416, 0.0], [0.0, 0.0, 1.2416]]}
  extraction: !RotationExtraction {}
  tracker: !ModifiedTrace {KR: 200.0, KOmega: 8.0}
overrides:
  - offset: [1.0, 1.0, 0.0]
    initial:
      position: [4.0, 3.0, -1.0]
      attitude: [[-0.059978011, 0.921127072, -0.384613515], [0.269777139, 0.385926781, 0.882202253], [0.961053034, -0.050847197, -0.271646147]]
  - offset: [-1.0, 1.0, 0.0]
    initial:
      position: [-3.0, 4.0, -2.0]
      velocity: [0.5, 0.0, 0.0]
      attitude: [[-0.178928697, -0.965462630, -0.189384348], [-0.981589564, 0.162101503, 0.101019953], [-0.066831502, 0.203973068, -0.976692653]]
  - offset: [-1.0, -1.0, 0.0]
    initial:
      position: [-4.0, -2.0, 0.0]
      attitude: [[-0.310685579, -0.592350916, -0.743367246], [-0.813284987, -0.239129340, 0.530457056], [-0.491977642, 0.769374779, -0.407456070]]
  - offset: [1.0, -1.0, 0.0]
    initial:
      position: [2.0, -4.0, -4.0]
      angular_velocity: [0.0, 0.3, 0.0]
      attitude: [[0.910947220, 0.302570011, 0.280404263], [0.305489911, -0.038002059, -0.951436681], [-0.277220268, 0.952369273, -0.127049956]]
graph: {kind: consensus, kappa: 0.5, symmetric: true, edges: [[0, 1], [1, 2], [2, 3], [3, 0]]}
formation: {M1: [2.0, 2.0, 2.0], M2: [5.0, 5.0, 5.0], K1: [1.0, 1.0, 1.0], K2: [1.5, 1.5, 1.5]}
target: {position: [0.0, 0.0, -3.0]}
simulation: {duration: 30.0, accuracy: 1.0e-4, max_step: 0.05}
