# A line of three vehicles whose links are sampled and delayed (se3drake.loops.formation_loop's
# link_delay), with a finite link-delay margin inside the scan.
#
# What: vehicle 0 leads (pinned to x_d = (0, 0, -2), b = 1); the links are two-way and
# close a ring (0-1, 1-2, 2-0, symmetric: true, unit weights), so the delayed signals sit
# inside feedback cycles (in a one-way tree they only feed forward and cannot destabilise
# anything).  The vehicles line up 2 m apart along x1 (the graph is a ring, the shape a
# line).  What a vehicle receives of a neighbour's (x, v) is sampled every 50 ms (a 20 Hz
# radio link) and delayed by 50 ms (one period; one SampleAndHoldDelay per source vehicle:
# a broadcast per period); its own state and the target stay live.  Vehicle 2 starts
# rolled by 2.5 rad.
#
# Gains: Table 5.2 levels (M1 = 2, M2 = 5) with K1 = 4, K2 = 3 (Section 5.1 and
# Theorem 4.3.1 (i) hold: M1 < M2/2, M23 < g); kp = K1 = 4, kd = K2 + K1/K2 = 4.333.
# L + B = [[3,-1,-1],[-1,2,-1],[-1,-1,2]] has the distinct real eigenvalues 0.268, 3,
# 3.732 (Ren's condition: Re > 0), each giving s^2 + kd lambda s + kp lambda per axis:
# -0.581 +- 0.857i, -1 and -12, -0.983 and -15.19.  Attitude gains: Section 5.4.1.
#
# Link parameters, and why (a scan with se3drake.studies.formation_analysis.delay_margin_formation,
# scan to 3 s, from the previous file: chain 0-1-2, K1 = 1, K2 = 1.5, h = 100 ms, 200 ms):
# the chain with the live pin b = 1 never lost stability up to 3 s, and neither did weights
# 0.25 to 2, (K1, K2) from (2, 1.5) to (5.06, 3.375), nor a ring at h = 100 ms with
# K1 <= 2.25; weight 2.5 (or K1 = 8, K2 = 3) is unstable already at zero delay (the
# sampling itself), and in between (chain K1 = 6.25, ring K1 = 3.06) the crossings (344 ms,
# 527 ms) are shallow (spectral radius <= 1.0014).
# A weak pin (kind: pinned, b_0 = 0.5 or 0.25) does cross (1.40 s and 0.89 s at K1 = 4,
# K2 = 3), but through the slow mode: the spectral radius peaks at 1.0003, a growth of
# 0.003 1/s that a 60 s simulation cannot show.  The ring with K1 = 4, K2 = 3 crosses
# through its fast velocity poles (-12, -15.2 1/s): margin 130 ms at h = 100 ms, 144 ms at
# h = 50 ms (K1 = 3.24 .. 3.61: 157 .. 143 ms at h = 100 ms; 149 ms at h = 50 ms), with a
# sharp crossing (spectral radius 1.0165 at 1.25 x the margin, growth 0.33 1/s).  Chosen:
# the ring, K1 = 4, K2 = 3, h = 50 ms, delay 50 ms: margin 143.9 ms = 2.9 x the file's
# delay (stable on [0, 125] ms of the h/2 grid, unstable from 143.9 ms; stability returns
# on about [350, 450] ms, not counted); at 50 ms the spectral radius is 0.9739; the
# simulation at 0.8 x / 1.25 x the margin decays / grows.
#
# Run:  se3drake simulate diagrams/formation/line_with_link_delay.yaml --out out/line
#       se3drake delay-margin diagrams/formation/line_with_link_delay.yaml --out out/line_dm
name: line_with_link_delay
description: "Three vehicles in a line, linked in a two-way ring, with a sampled, delayed link to each neighbour."
vehicles:
  - vehicle: {mass: 2.0, inertia: [[1.2416, 0.0, 0.0], [0.0, 1.2416, 0.0], [0.0, 0.0, 1.2416]]}
    initial: {position: [1.0, 1.0, 0.0]}
    offset: [0.0, 0.0, 0.0]
    tracker: !ModifiedTrace {KR: 200.0, KOmega: 8.0}
  - vehicle: {mass: 2.0, inertia: [[1.2416, 0.0, 0.0], [0.0, 1.2416, 0.0], [0.0, 0.0, 1.2416]]}
    initial: {position: [-1.0, 3.0, -1.0], velocity: [0.0, -0.5, 0.0]}
    offset: [-2.0, 0.0, 0.0]
    tracker: !ModifiedTrace {KR: 200.0, KOmega: 8.0}
  - vehicle: {mass: 2.0, inertia: [[1.2416, 0.0, 0.0], [0.0, 1.2416, 0.0], [0.0, 0.0, 1.2416]]}
    initial: {position: [-5.0, -2.0, -3.0], euler: [2.5, 0.0, 0.0]}
    offset: [-4.0, 0.0, 0.0]
    tracker: !ModifiedTrace {KR: 200.0, KOmega: 8.0}
graph: {kind: leader_follower, leader: 0, symmetric: true, edges: [[0, 1], [1, 2], [2, 0]]}
formation: {M1: [2.0, 2.0, 2.0], M2: [5.0, 5.0, 5.0], K1: [4.0, 4.0, 4.0], K2: [3.0, 3.0, 3.0]}
target: {position: [0.0, 0.0, -2.0]}
link_delay: {period: 0.05, delay: 0.05}
simulation: {duration: 25.0, accuracy: 1.0e-4, max_step: 0.05}
