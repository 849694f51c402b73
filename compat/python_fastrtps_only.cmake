# Included after project() of every interface package of the workspace
# (./kr6 setup passes -DCMAKE_PROJECT_INCLUDE=<this file>), so that the vendored
# packages under compat/ build unmodified yet generate only what kr6 uses:
# Python (rclpy) on rmw_fastrtps_cpp.
#
# Kept: rosidl_generator_type_description (type hashes), rosidl_generator_c,
# rosidl_typesupport_c (the dispatch rclpy hands to the rmw), rosidl_typesupport_fastrtps_c
# (what rmw_fastrtps_cpp serialises C messages with), rosidl_typesupport_introspection_c
# (rmw_fastrtps_cpp builds the XTypes type object of every endpoint from it: without it
# creating a publisher fails with "failed to register type object") and
# rosidl_generator_py.
# Skipped: the C++ generator and every C++ typesupport. The wire format and the RIHS01
# type hashes do not depend on which generators run; C++ nodes need a full build of
# these packages (colcon build without this file).

# Installed by copying, also under colcon's --symlink-install: ament's symlink install
# runs one `cmake -E create_symlink` process per file (moveit_msgs: 934 files, 20 s of
# its install on setup's critical path), and nobody edits generated files in place.
# ament_cmake_core reads the option when it is found, just below.
set(AMENT_CMAKE_SYMLINK_INSTALL OFF CACHE BOOL
  "kr6: interface packages are installed by copying (compat/python_fastrtps_only.cmake)" FORCE)

# Generators register themselves with ament_register_extension() when they are found;
# find ament_cmake_core first (its config is include-guarded) and then replace the
# macro so that the skipped ones never register.
find_package(ament_cmake_core REQUIRED)

set(KR6_SKIPPED_ROSIDL_GENERATORS
  rosidl_generator_cpp
  rosidl_typesupport_cpp
  rosidl_typesupport_fastrtps_cpp
  rosidl_typesupport_introspection_cpp)

macro(ament_register_extension extension_point package_name cmake_filename)
  list(FIND KR6_SKIPPED_ROSIDL_GENERATORS "${package_name}" _kr6_skipped_index)
  if(NOT "${extension_point}" STREQUAL "rosidl_generate_idl_interfaces"
      OR _kr6_skipped_index EQUAL -1)
    list(APPEND AMENT_EXTENSIONS_${extension_point} "${package_name}:${cmake_filename}")
  endif()
endmacro()

# The generated sources of one target share most of their headers: compile them as
# unity builds (batches of KR6_ROSIDL_UNITY_BATCH_SIZE). The __description.c files
# define the same static symbols for every referenced type and stay separate.
if(NOT DEFINED KR6_ROSIDL_UNITY_BATCH_SIZE)
  set(KR6_ROSIDL_UNITY_BATCH_SIZE 32)
endif()

function(_kr6_unity_build_rosidl_targets)
  get_directory_property(_targets BUILDSYSTEM_TARGETS)
  foreach(_target ${_targets})
    if(_target MATCHES
        "^${PROJECT_NAME}__rosidl_(generator_c|generator_py|typesupport_c|typesupport_fastrtps_c|typesupport_introspection_c)$")
      set_target_properties(${_target} PROPERTIES
        UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE ${KR6_ROSIDL_UNITY_BATCH_SIZE})
      get_target_property(_sources ${_target} SOURCES)
      foreach(_source ${_sources})
        if(_source MATCHES "__description\\.c$")
          set_source_files_properties(${_source} PROPERTIES SKIP_UNITY_BUILD_INCLUSION ON)
        endif()
      endforeach()
    endif()
  endforeach()
endfunction()

cmake_language(DEFER CALL _kr6_unity_build_rosidl_targets)
