<?xml version="1.0"?>
<package format="3">
  <name>kr6_description</name>
  <version>0.1.0</version>
  <description>KR 6-2 parameters (single source of truth), model loader, DH chain, URDF generator and robot_state_publisher (/robot_description, /tf_static, /tf).</description>
  <maintainer email="kr6@example.com">kr6 developers</maintainer>
  <license>Apache-2.0</license>

  <depend>rcl</depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>kr6_interfaces</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
