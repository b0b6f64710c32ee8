cmake_minimum_required(VERSION 3.21)  # DIRECTORY IMPORTED_TARGETS
project(poe_calibration_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(action_msgs REQUIRED)

# The ROS 2 Jazzy pip wheels export `<pkg>__rosidl_generator_py` targets whose
# INTERFACE_INCLUDE_DIRECTORIES name the wheel build machine's Python
# (/opt/python/cp311-cp311/...). Those folders do not exist here and CMake
# refuses imported targets with missing include dirs, so drop them. On a real
# ROS install no such paths exist and this changes nothing. It runs after
# rosidl_generate_interfaces, which imports more of them (service_msgs, ...).
function(poe_filter_opt_python_includes)
  get_property(imported DIRECTORY PROPERTY IMPORTED_TARGETS)
  foreach(target ${imported})
    if(target MATCHES "__rosidl_generator_py$")
      get_target_property(dirs ${target} INTERFACE_INCLUDE_DIRECTORIES)
      if(dirs)
        list(FILTER dirs EXCLUDE REGEX "^/opt/python/")
        set_target_properties(${target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${dirs}")
      endif()
    endif()
  endforeach()
endfunction()
rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/CalibratedModel.msg"
  "msg/CalibrationStatus.msg"
  "srv/Identify.srv"
  "action/RunPlan.action"
  DEPENDENCIES std_msgs geometry_msgs action_msgs
)

poe_filter_opt_python_includes()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
