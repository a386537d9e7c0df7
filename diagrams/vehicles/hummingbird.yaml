# Ascending Technologies Hummingbird quadrotor, as modelled by the RotorS simulator.
#
# Sources (stored public copies read for this file):
#  [RS]  ethz-asl/rotors_simulator, rotors_description/urdf/hummingbird.xacro ("Properties
#        (Taken from Novel Dynamic Inversion Architecture Design for Quadrocopter Control by
#        Jian Wang et al.)"): mass 0.68 kg, body inertia ixx = iyy = 0.007, izz = 0.012
#        kg m^2, arm_length 0.17 m, motor_constant 8.54858e-06 kg m/s^2 (N/(rad/s)^2),
#        moment_constant 0.016 m, time_constant_up 0.0125 s (down 0.025 s), max_rot_velocity
#        838 rad/s, rotor_drag_coefficient 8.06428e-05, mass_rotor 0.009 kg, radius_rotor
#        0.1 m, rotor cuboid width 0.015 m.
#  [RM]  ethz-asl/rotors_simulator, rotors_gazebo_plugins/src/gazebo_motor_model.cpp: thrust
#        motor_constant w^2, yaw torque moment_constant x thrust, rotor drag
#        -|w| rotor_drag_coefficient v_perp (per rotor; no axial term).
#
# The RotorS rotors sit on the body axes (front, left, back, right at arm_length): the "+"
# layout of !Quadrotor, no frame change.  Not used: RotorPy's hummingbird_params.py (a 0.5 kg
# GRASP Hummingbird, inertia 3.65e-3/3.68e-3/7.03e-3, another vehicle); the rotor-drag
# coefficients of Faessler et al., RA-L 3(2) 2018 (identified on their own quadrotor, not a
# Hummingbird; not verified here).  Body (quadratic) drag: no measured Cd and A published.
# Gravity: the scenario default (9.81 m/s^2).
vehicle:
  mass: 0.68                  # kg, [RS] mass
  inertia:                    # kg m^2, [RS] body_inertia (products 0.0)
    - [0.007, 0.0, 0.0]       # [RS] ixx, ixy, ixz
    - [0.0, 0.007, 0.0]       # [RS] ixy, iyy, iyz
    - [0.0, 0.0, 0.012]       # [RS] ixz, iyz, izz
actuator: !Quadrotor
  gamma: 8.54858e-06          # N s^2, [RS] motor_constant (thrust = motor_constant w^2 [RM])
  b: 1.3677728e-07            # N m s^2, derived: [RS] moment_constant 0.016 m x motor_constant [RM]
  I_rz: 7.66875e-06           # kg m^2, derived: cuboid m (x^2 + y^2)/12 with [RS]'s rotor (0.009 kg, 0.1 x 0.015 m)
  d: 0.17                     # m, [RS] arm_length
  k_speed: 4.9267524e-04      # N m s, allocation speed-loop gain (a controller choice): speed-loop time constant at hover I_rz/(2 b Omega_hover + k_speed) = [RS] time_constant_up 0.0125 s
  max_motor_torque: 0.096051024   # N m, derived: b x [RS] max_rot_velocity 838 rad/s squared (6.0 N a rotor, 3.6 m g in all)
  gyroscopic: false           # the thesis's rotor model (no gyroscopic torque)
drag:
  # Rotor drag F = -diag(dx, dy, dz) v_body at hover (N s/m), for se3drake.blocks.environment.drag: derived
  # [RS] rotor_drag_coefficient x (sum of hover rotor speeds, 4 x 441.684 rad/s) [RM].
  rotor_drag: [0.14247, 0.14247, 0.0]   # N s/m, derived: 8.06428e-05 x 1766.74 rad/s in-plane; RotorS has no axial rotor drag (dz = 0)
  thrust_scaled: true        # se3drake.blocks.environment.drag.Drag: scale by sqrt(u1/(m g)), i.e. by rotor speed: RotorS's drag is -|w| c v_perp per rotor
