cmake_minimum_required(VERSION 3.16)
project(tf2_msgs)

# Wire-compatible stand-in for tf2_msgs (not published on PyPI): the identical
# TFMessage definition, so /tf in kr6 bags is read by Foxglove and ros2 bag as usual.
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TFMessage.msg"
  DEPENDENCIES geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
