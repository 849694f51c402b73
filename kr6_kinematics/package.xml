<?xml version="1.0"?>
<package format="3">
  <name>kr6_kinematics</name>
  <version>0.1.0</version>
  <description>KR 6-2 forward/inverse kinematics core, motion planning core, kinematics_server and motion_server.</description>
  <maintainer email="kr6@example.com">kr6 developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>kr6_description</exec_depend>
  <exec_depend>kr6_interfaces</exec_depend>
  <depend>moveit_msgs</depend>
  <depend>rcl</depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
