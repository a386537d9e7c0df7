# Bitcraze Crazyflie 2.0 nano quadrotor (27 g, brushed motors, 45 mm propellers, legacy props).
#
# Sources (stored public copies read for this file; "unverified" = not checked against the
# primary document):
#  [BC]  bitcraze/crazyflie-firmware, src/platform/interface/platform_defaults_cf2.h
#        (ARM_LENGTH, CF_MASS at commit 2c311078; THRUST_MAX, THRUST2TORQUE in later versions).
#  [BCL] bitcraze/crazyflie-firmware, src/modules/src/controller/controller_lee.c: the inertia
#        diagonal, citing J. Foerster, "System Identification of the Crazyflie 2.0 Nano
#        Quadrocopter", BSc thesis, ETH Zurich, 2015.
#  [RP]  spencerfolk/rotorpy, rotorpy/vehicles/crazyflie_params.py (k_eta "inferred from 14.5 g
#        thrust at 2500 rad/s"; rotor_speed_max).
#  [BT]  Bitcraze wiki "misc:investigations:thrust" (PWM-to-thrust table; total thrust 24.4,
#        28.6, 32.8 g at 15924, 17174, 18179 rpm) and blog "Measuring propeller RPM part 3"
#        (2015: "zero to 25k rpm in about 180 ms").
#  [CS]  gsilano/CrazyS, rotors_description/urdf/crazyflie2.xacro (RotorS model of the
#        Crazyflie: rotor cuboid mass_rotor 0.0005 kg, radius_rotor 0.0225 m, width 0.007 m;
#        time_constant_up 0.0125 s, itself RotorS's Hummingbird value).
#  [PB]  utiasDSL/gym-pybullet-drones, gym_pybullet_drones/assets/cf2x.urdf (drag_coeff_xy
#        9.1785e-7, drag_coeff_z 10.311e-7 kg/rad: Foerster's K_aero, force = -K_aero
#        (sum of rotor speeds) v; attributed to Foerster 2015, unverified).
#
# Frame.  The Crazyflie is an X quadrotor (the firmware mixes with 0.707 ARM_LENGTH); the
# !Quadrotor model is "+" (rotors on the body axes at distance d), which is the same vehicle
# in a body frame turned 45 deg about z_b, with d the centre-to-rotor distance.  The inertia
# tensor is used as published (in Foerster's frame), not rotated: its diagonal is nearly
# axisymmetric (16.57 vs 16.66 e-6), so turning it by 45 deg changes the diagonal by the
# product Ixy (0.83e-6, 5 %); that approximation is kept.
#
# Rejected alternatives (recorded, not used): RotorPy's k_m 7.8e-10 (torque/thrust 0.034 m,
# its own note: "k_drag is mostly made up"); CrazyS's motor_constant 1.28192e-8 (gives a hover
# at 2273 rad/s = 21700 rpm, against Bitcraze's measured ~16600 rpm for 27 g);
# gym-pybullet-drones' inertia 1.4e-5/2.17e-5 and arm 0.0397 m.  Body (quadratic) drag:
# no measured Cd and A are published for the Crazyflie, so none is given.
# Gravity: the scenario default (9.81 m/s^2).
vehicle:
  mass: 0.027                 # kg, [BC] CF_MASS 0.027f (Crazyflie 2.0; 2.1 firmware: 0.029)
  inertia:                    # kg m^2, Foerster 2015: diagonal from [BCL]; products as attributed to Foerster in public parameter files, unverified
    - [16.571710e-6, 0.830806e-6, 0.718277e-6]    # Ixx [BCL], Ixy, Ixz (unverified)
    - [0.830806e-6, 16.655602e-6, 1.800197e-6]    # Ixy (unverified), Iyy [BCL], Iyz (unverified)
    - [0.718277e-6, 1.800197e-6, 29.261652e-6]    # Ixz, Iyz (unverified), Izz [BCL]
actuator: !Quadrotor
  gamma: 2.3e-08              # N s^2 (N/(rad/s)^2), thrust coefficient: [RP] k_eta; [BT]'s table gives 2.15e-8 to 2.22e-8 (with it, hover at 16200 rpm; the table puts 27 g near 16700 rpm)
  b: 1.37184696e-10           # N m s^2, rotor drag torque: derived, [BC] THRUST2TORQUE 0.005964552 m (Foerster's torque/thrust ratio) x gamma
  I_rz: 2.3135417e-08         # kg m^2, derived: cuboid m (x^2 + y^2)/12 with [CS]'s rotor (0.0005 kg, 0.0225 x 0.007 m); open-loop speed time constant I_rz/(2 b Omega_hover) = 0.050 s, as [BT]'s 0-25k rpm in ~180 ms
  d: 0.046                    # m, centre to rotor: [BC] ARM_LENGTH 0.046f (92 mm motor to motor)
  k_speed: 1.3852921e-06      # N m s, allocation speed-loop gain (a controller choice, not a vehicle number): sets the speed loop's time constant at hover I_rz/(2 b Omega_hover + k_speed) to [CS]'s time_constant_up 0.0125 s
  max_motor_torque: 6.710121e-04   # N m, derived: THRUST2TORQUE x THRUST_MAX 0.1125 N per rotor [BC] (steady speed up to 2212 rad/s, under [RP]'s rotor_speed_max 2500 rad/s)
  gyroscopic: false           # the thesis's rotor model (no gyroscopic torque)
drag:
  # Rotor drag F = -diag(dx, dy, dz) v_body at hover (N s/m), for se3drake.blocks.environment.drag: derived
  # [PB] K_aero x (sum of hover rotor speeds, 4 x 1696.77 rad/s with gamma above).
  rotor_drag: [6.2295e-03, 6.2295e-03, 6.9982e-03]   # N s/m, derived: 9.1785e-7 and 10.311e-7 kg/rad [PB] x 6787.07 rad/s
  thrust_scaled: true        # se3drake.blocks.environment.drag.Drag: scale by sqrt(u1/(m g)), i.e. by rotor speed: Foerster's K_aero multiplies the sum of rotor speeds
