cmake_minimum_required(VERSION 3.16)
project(kr6_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ErrorCodes.msg"
  "msg/IKSolution.msg"
  "msg/MotionSegment.msg"
  "srv/GetPositionFK.srv"
  "srv/GetPositionIK.srv"
  "srv/GetInverseDynamics.srv"
  "srv/SetJointState.srv"
  "srv/StepSimulation.srv"
  "action/ExecuteMotion.action"
  DEPENDENCIES std_msgs geometry_msgs sensor_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
