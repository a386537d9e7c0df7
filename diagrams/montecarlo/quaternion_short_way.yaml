# The quaternion loop of thesis Figure 5.5 with the discontinuous "short way" stabilizer
# tau_d = -K_Q sign(eta) nu(Q) - K_Omega Omega (sign(0) = +1), which does not unwind
# (see se3drake/blocks/control/attitude_stabilizer.py).  Same vehicle, gains and integrator as
# diagrams/thesis/fig5_5_quaternion_upright.yaml; only tracker.sign differs.
# Run: se3drake montecarlo diagrams/montecarlo/quaternion_short_way.yaml --samples 200 --seed 1 --workers 2 --duration 25 --out analysis/montecarlo/quaternion_short_way
name: quaternion_short_way
description: "Figure 5.5's quaternion loop with QuaternionPD sign: short_way (no unwinding)."
vehicle:
  mass: 2.0
  inertia: [[1.2416, 0.0, 0.0], [0.0, 1.2416, 0.0], [0.0, 0.0, 1.2416]]
  gravity: 9.81
  representation: quaternion
initial:
  position: [1.0, 1.0, 1.0]
  velocity: [0.0, 0.0, 0.0]
  attitude: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
  angular_velocity: [0.0, 0.0, 0.0]
target_position: [0.0, 0.0, 0.0]
translational: !NestedSaturation
  M1: [2.0, 2.0, 2.0]
  M2: [5.0, 5.0, 5.0]
  K1: [1.0, 1.0, 1.0]
  K2: [1.0, 1.0, 1.0]
extraction: !QuaternionExtraction
  theta: 0.0
tracker: !QuaternionPD
  KQ: 160.0
  KOmega: 30.0
  sign: short_way
simulation:
  duration: 20.0
  integrator: runge_kutta3
  accuracy: 1.0e-4
  max_step: 0.1
  log_period: 0.0
