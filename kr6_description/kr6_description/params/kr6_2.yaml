# KUKA KR 6-2 — the single source of truth for the robot.
#
# Every value has its unit and its source. Angles may be given in "deg" or "rad";
# the loader converts to SI (rad, m, kg, kg*m^2, s). The URDF, the Pinocchio model and
# the DH chain are all built from this file; nothing is typed twice.
#
# Sources:
#   thesis   "Modelling and Simulation of KUKA KR6 Robot Manipulator" (MSc), §4.6 and
#            appendix B1 (the ARTE toolbox parameter file robots/kuka/KR6_2).
#   arte     ARTE (A Robotics Toolbox for Education), robots/equipment/end_tools/
#            milling_machine (TCP of the milling spindle used in appendix B7), and
#            load_motors([5 5 5 4 4 4]) (rotor inertia, friction).
#   kr6      this project, justified in the `source` text.
format: kr6_robot_parameters/1
name: KUKA KR 6-2

joints:
  names: [joint_a1, joint_a2, joint_a3, joint_a4, joint_a5, joint_a6]

links:
  names: [link_1, link_2, link_3, link_4, link_5, link_6]
  base: base_link
  flange: flange
  tool: tool0

dh:
  convention: standard   # T_{i-1,i} = Rz(q_i + theta_offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i)
  theta_offset: {value: [0, -90, 0, 0, 0, 0], unit: deg, source: "thesis B1: theta = [q1, q2-pi/2, q3, q4, q5, q6]"}
  d:            {value: [0.675, 0, 0, -0.67, 0, -0.115], unit: m, source: "thesis B1 robot.DH.d"}
  a:            {value: [0.26, 0.68, -0.035, 0, 0, 0], unit: m, source: "thesis B1 robot.DH.a"}
  alpha:        {value: [-90, 0, 90, -90, 90, 180], unit: deg, source: "thesis B1 robot.DH.alpha"}

limits:
  position_min: {value: [-185, -155, -130, -350, -130, -350], unit: deg, source: "thesis B1 robot.maxangle"}
  position_max: {value: [185, 35, 154, 350, 130, 350], unit: deg, source: "thesis B1 robot.maxangle"}
  velocity:     {value: [156, 156, 156, 343, 362, 659], unit: deg/s, source: "thesis B1 robot.velmax"}
  acceleration_time: {value: 0.1, unit: s, source: "thesis B1: robot.accelmax = robot.velmax / 0.1"}
  jerk_time:
    value: 0.05
    unit: s
    source: >-
      kr6: jerk = acceleration / 0.05 s. The acceleration ramps up in half the thesis's
      0.1 s acceleration time, so a full-speed PTP keeps a near-trapezoidal profile (its
      duration grows by at most 0.05 s) while the jerk stays finite, as on a KUKA KRC
      controller with its default smoothing.
  effort:
    value: [1800, 2500, 1000, 250, 260, 420]
    unit: N*m
    source: >-
      kr6: joint-side drive limit, sized so that the arm is never torque-limited inside
      its own velocity and acceleration limits: every axis at full acceleration and
      speed at once, gravity and reflected rotor inertia included, anywhere in the
      workspace, needs at most 1631, 2234, 870, 216, 228, 381 N*m (about 10 % margin
      left; checked by test_model.py::test_effort_limits_cover_full_acceleration).
      At the motor (gear ratio 300) that is 6.0, 8.3, 3.3, 0.8, 0.9, 1.4 N*m, the peak
      torque of servo motors with the rotor inertias below.
  cartesian_velocity: {value: 1.0, unit: m/s, source: "thesis B1 robot.linear_velmax (not specified by KUKA)"}

dynamics:
  gravity: {value: [0, 0, -9.81], unit: m/s^2, source: "kr6: physical gravity in base_link (the thesis passes +9.81, see README)"}
  masses:  {value: [25, 27, 15, 10, 2.5, 1.5], unit: kg, source: "thesis B1 robot.dynamics.masses"}
  com:
    value:
      - [0, 0, 0]
      - [-0.05, 0.006, 0.1]
      - [-0.0203, -0.0141, 0.070]
      - [0, 0.019, 0]
      - [0, 0, 0]
      - [0, 0, 0.032]
    unit: m
    source: "thesis B1 robot.dynamics.r_com, in each link's DH frame"
  inertia:
    # rows: Ixx Iyy Izz Ixy Iyz Ixz, about the centre of mass, axes of the link's DH frame
    value:
      - [0, 0.35, 0, 0, 0, 0]
      - [0.13, 0.524, 0.539, 0, 0, 0]
      - [0.066, 0.086, 0.0125, 0, 0, 0]
      - [1.8e-3, 1.3e-3, 1.8e-3, 0, 0, 0]
      - [0.3e-3, 0.4e-3, 0.3e-3, 0, 0, 0]
      - [0.15e-3, 0.15e-3, 0.04e-3, 0, 0, 0]
    unit: kg*m^2
    source: "thesis B1 robot.dynamics.Inertia"

drives:
  gear_ratio:    {value: [300, 300, 300, 300, 300, 300], unit: "1", source: "thesis B1 robot.motors.G"}
  rotor_inertia: {value: [8.31e-5, 8.31e-5, 8.31e-5, 3.68e-5, 3.68e-5, 3.68e-5], unit: kg*m^2, source: "arte load_motors([5 5 5 4 4 4])"}
  viscous_friction: {value: [0, 0, 0, 0, 0, 0], unit: N*m*s/rad, source: "arte motor table (motor side, B)"}
  coulomb_friction: {value: [0, 0, 0, 0, 0, 0], unit: N*m, source: "arte motor table (motor side, Fc)"}

tools:
  default: none
  none:
    translation: {value: [0, 0, 0], unit: m, source: "kr6: tool0 = flange"}
    quaternion_xyzw: {value: [0, 0, 0, 1], unit: "1", source: "kr6"}
  milling_spindle:
    translation: {value: [0.090, 0, 0.375], unit: m, source: "arte end_tools/milling_machine robot.TCP (thesis B7 milling_tool)"}
    quaternion_xyzw: {value: [0, 0, 0, 1], unit: "1", source: "arte end_tools/milling_machine robot.TCP"}
