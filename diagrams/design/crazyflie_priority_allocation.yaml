# Crazyflie 2.0 at its thrust limits with the priority allocation: the upside-down recovery
# of thesis Figure 5.2 (diagrams/thesis/fig5_2_rotation_upside_down.yaml: the same initial
# state, target and translational law) flown by the Crazyflie of
# diagrams/vehicles/crazyflie.yaml with its real rotor limits, the allocation desaturating
# as PX4's ControlAllocationSequentialDesaturation does (thrust and roll/pitch kept, yaw
# given up first: se3drake/blocks/vehicle/desaturation.py).  Issue 22, item 2.
#
# The actuator block is the vehicle file's, written out: a scenario's actuator replaces the
# vehicle file's whole, and `allocation` is the only number changed (tests/test_priority_allocation.py
# checks that every other one equals diagrams/vehicles/crazyflie.yaml).
#
# How the gains were chosen.
#  * Translation: Figure 5.2's law as printed (Table 5.2: M1j = 2, M2j = 5, K1 = K2 = 1; the
#    law is per unit mass, so the same accelerations on the 27 g vehicle): |T_d| <=
#    m sqrt(5^2 + 5^2 + (g + 5)^2) = 0.443 N, 98.5 % of the four rotors' steady 0.45 N
#    (THRUST_MAX 0.1125 N each): the recovery commands the rotors to their limits.
#  * Attitude: (5.3) placed as diagrams/vehicles/hover_crazyflie.yaml does (J_bar = 1.6614e-5
#    kg m^2, A - a_2 = 2, zeta = 0.8), at omega_n = 22 rad/s instead of 15 (the hover file's
#    gains never saturate an allocation in this recovery: the clip and priority runs are
#    identical): K_R = omega_n^2 J_bar / 2 = 4.0206e-3 N m, K_Omega = 2 zeta omega_n J_bar =
#    5.848e-4 N m s (roll 22.6 rad/s, zeta 0.78; yaw, Izz = 2.93e-5: 16.2 rad/s, zeta 0.62).
# Check: `se3drake linearize` (at the target): asymptotically stable, spectral abscissa
#  -0.60 1/s; roll/pitch -24.1 +- 26.3j and -26.3 +- 30.8j, yaw -8.8 +- 8.4j with the
#  12.5 ms rotor lag.
# Measured (20 s, compiled backend, equal to the diagram's: tests/test_compiled.py), this file
#  against the same file with `allocation: clip`, and both at the hover file's gains
#  (omega_n 15: KR 1.87e-3, KOmega 4.0e-4) and at omega_n 30 (KR 7.4763e-3, KOmega 7.9747e-4):
#   omega_n alloc     settled  upright  z drop  max yaw  saturated  alloc.sat.  torque lost        thrust lost
#                     (s)      (s)      (m)     (deg)    (s)        (s)         (N m s, u2/u3/u4)  (N s)
#   15      clip      14.89    1.34     9.05    3.6      0.06       0.00        0 / 0 / 0          0
#   15      priority  14.89    1.34     9.05    3.6      0.06       0.00        0 / 0 / 0          0
#   22      clip      11.87    0.68     5.08    4.0      0.24       0.20        9.6e-5/6.8e-6/1.3e-5  2.2e-3
#   22      priority  11.81    0.76     5.01    3.9      0.31       0.26        0 / 0 / 7.8e-5     6.9e-4
#   30      clip      10.66    0.44     3.60    5.5      0.46       0.36        5.4e-4/1.3e-4/6.6e-5  1.4e-2
#   30      priority  11.12    0.66     4.05    97.6     1.76       1.60        4.9e-4/0/1.3e-2    2.5e-2
#  (settled: summary.json settling_time_s, 0.05 m; upright: tilt under 10 deg from then on;
#  z drop: the largest fall below the start; saturated: time_saturated_s, any rotor command
#  at a limit, the speed loop's included; alloc. sat.: time_allocation_saturated_s; torque
#  and thrust lost: torque_lost_by_axis_Nms, thrust_lost_Ns.)  Every run recovers (final
#  error under 2.4e-3 m).  At the hover file's gains no allocation saturates and the two
#  runs are identical; at 22 rad/s (this file) the priority allocation keeps roll and pitch
#  whole (the clip drops 1e-4 N m s, mostly roll), drops a third of the clip's thrust (6.9e-4
#  against 2.2e-3 N s) and settles 0.06 s sooner, upright 0.08 s later; at 30 rad/s giving up yaw lets the heading run to 98 deg (the
#  Crazyflie's yaw authority is the rotors' torque/thrust ratio, 6 mm, against the 46 mm arm
#  of roll and pitch), the yaw demand then saturates the rotors for 1.6 s and the recovery
#  is slower than the clip's (11.12 against 10.66 s, 0.45 m more fall).
# Run: se3drake simulate diagrams/design/crazyflie_priority_allocation.yaml --out out/crazyflie_priority_allocation
name: crazyflie_priority_allocation
description: "Crazyflie 2.0 at its thrust limits, priority allocation (PX4's sequential desaturation): Figure 5.2's upside-down recovery."
vehicle: crazyflie              # diagrams/vehicles/crazyflie.yaml: mass, inertia (every number sourced there)
actuator: !Quadrotor            # diagrams/vehicles/crazyflie.yaml's rotors, every number as there
  gamma: 2.3e-08
  b: 1.37184696e-10
  I_rz: 2.3135417e-08
  d: 0.046
  k_speed: 1.3852921e-06
  max_motor_torque: 6.710121e-04
  gyroscopic: false
  allocation: priority          # clip (the default): each rotor clipped on its own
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
extraction: !RotationExtraction
  heading: !ConstantHeading
    direction: [1.0, 0.0, 0.0]
tracker: !ModifiedTrace
  KR: 4.0206e-3
  KOmega: 5.848e-4
  a: [0.9, 1.0, 1.1]
simulation:
  duration: 20.0
  integrator: runge_kutta3
  accuracy: 1.0e-4
  max_step: 0.05
  log_period: 0.01
