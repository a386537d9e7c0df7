# A box flown through its corners: five waypoints (a 4 m square at 2 m altitude, back to
# the start) joined by a minimum-snap polynomial (Mellinger and Kumar 2011; solved as a
# Drake MathematicalProgram QP, se3drake.blocks.reference.waypoints.Waypoints), at rest at both ends, with
# continuity up to the snap at the corners.  The two-stage loop of Figure 4.1 tracks it
# from hover at the first corner; the yaw follows the reference (!YawReference): a
# quarter turn per leg.
# Run: se3drake simulate diagrams/tracking/waypoints_box.yaml --out out/box
name: waypoints_box
description: "Minimum-snap box through five waypoints (4 m square, 2 m up), tracked with the yaw turning a quarter per leg."
vehicle:
  mass: 2.0
  inertia: [[1.2416, 0.0, 0.0], [0.0, 1.2416, 0.0], [0.0, 0.0, 1.2416]]
  gravity: 9.81
  representation: rotation_matrix
initial:
  position: [0.0, 0.0, -2.0]
  velocity: [0.0, 0.0, 0.0]
  attitude: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
  angular_velocity: [0.0, 0.0, 0.0]
reference: !Waypoints
  points: [[0.0, 0.0, -2.0], [4.0, 0.0, -2.0], [4.0, 4.0, -2.0], [0.0, 4.0, -2.0],
           [0.0, 0.0, -2.0]]
  times: [0.0, 4.0, 8.0, 12.0, 16.0]
  yaws: [0.0, 1.5707963267948966, 3.141592653589793, 4.71238898038469, 6.283185307179586]
translational: !NestedSaturation {M1: [2.0, 2.0, 2.0], M2: [5.0, 5.0, 5.0], K1: [1.0, 1.0, 1.0], K2: [1.0, 1.0, 1.0]}
extraction: !RotationExtraction
  heading: !YawReference {yaw: 0.0}
tracker: !ModifiedTrace {}
simulation:
  duration: 22.0
  integrator: runge_kutta3
  accuracy: 1.0e-6
  max_step: 0.1
  log_period: 0.02
