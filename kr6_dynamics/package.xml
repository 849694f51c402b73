<?xml version="1.0"?>
<package format="3">
  <name>kr6_dynamics</name>
  <version>0.1.0</version>
  <description>KR 6-2 dynamics core (RNE, Euler-Lagrange, Pinocchio), dynamics_server and sim_robot.</description>
  <maintainer email="kr6@example.com">kr6 developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>kr6_description</exec_depend>
  <exec_depend>kr6_interfaces</exec_depend>
  <exec_depend>kr6_kinematics</exec_depend>
  <exec_depend>control_msgs</exec_depend>
  <exec_depend>controller_manager_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
