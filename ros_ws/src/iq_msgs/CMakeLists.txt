cmake_minimum_required(VERSION 3.20)
project(iq_msgs C CXX)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/SampledValues.msg"
  "msg/Trip.msg"
  "msg/FaultEvent.msg"
  "msg/RelayState.msg"
  "msg/StreamProgress.msg"
  DEPENDENCIES builtin_interfaces std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

# The ROS 2 PyPI wheels were built in a manylinux image and their CMake exports
# name that image's Python include directory (/opt/python/.../include/python3.x),
# which does not exist on an installed machine; CMake refuses to generate with a
# non-existent path in an imported target's INTERFACE_INCLUDE_DIRECTORIES.
# Drop such paths once every target is known, i.e. at the end of this directory.
function(iq_msgs_drop_missing_include_dirs)
  get_property(_targets DIRECTORY PROPERTY IMPORTED_TARGETS)
  foreach(_target IN LISTS _targets)
    get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT _dirs)
      continue()
    endif()
    set(_kept "")
    foreach(_dir IN LISTS _dirs)
      if(_dir MATCHES "^\\$<" OR EXISTS "${_dir}")
        list(APPEND _kept "${_dir}")
      endif()
    endforeach()
    set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
  endforeach()
endfunction()
cmake_language(DEFER CALL iq_msgs_drop_missing_include_dirs)
