# The lbl_msgs ROS 2 Jazzy interfaces, built by scikit-build-core from `pip install`.
# Build tools and ROS packages come from the ros-* wheels in the build environment;
# see docs/ros2-from-wheels.md for the pitfalls handled below.
cmake_minimum_required(VERSION 3.21)  # 3.21: DIRECTORY property IMPORTED_TARGETS
project(lbl_msgs C CXX)

# The ros-* wheels install a ROS prefix (lib/, share/) into the build environment's prefix,
# four levels above ament_package/__init__.py. ament and rosidl find packages through
# AMENT_PREFIX_PATH and CMAKE_PREFIX_PATH, so both must name it before find_package().
find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module NumPy)
execute_process(
  COMMAND "${Python3_EXECUTABLE}" -c
    "import pathlib, ament_package; print(pathlib.Path(ament_package.__file__).parents[4])"
  OUTPUT_VARIABLE ROS_WHEEL_PREFIX
  OUTPUT_STRIP_TRAILING_WHITESPACE
  COMMAND_ERROR_IS_FATAL ANY)
message(STATUS "ROS prefix from the ros-* wheels: ${ROS_WHEEL_PREFIX}")
set(ENV{AMENT_PREFIX_PATH} "${ROS_WHEEL_PREFIX}")
list(PREPEND CMAKE_PREFIX_PATH "${ROS_WHEEL_PREFIX}")

# Generated Python goes to site-packages; everything else (lib/, share/) goes to the wheel's
# data dir, i.e. <venv>/lib and <venv>/share (wheel.install-dir = "/data" in pyproject.toml).
set(PYTHON_INSTALL_DIR "${SKBUILD_PLATLIB_DIR}")

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(service_msgs REQUIRED)  # srv/Interrogate.srv; found here so the fix below covers it

# The wheels' exported *__rosidl_generator_py targets carry the include dirs of the machine
# that built them (/opt/python/cp311-cp311/...); CMake refuses to generate with missing
# include dirs. Re-point them at this interpreter's Python and NumPy headers.
get_directory_property(_imported_targets IMPORTED_TARGETS)
foreach(_target IN LISTS _imported_targets)
  if(_target MATCHES "__rosidl_generator_py$")
    set_target_properties(${_target} PROPERTIES
      INTERFACE_INCLUDE_DIRECTORIES "${Python3_INCLUDE_DIRS};${Python3_NumPy_INCLUDE_DIRS}")
  endif()
endforeach()

set(MSG_FILES
  msg/RangeMeasurement.msg
  msg/GliderAttitude.msg
  msg/Interrogation.msg
  msg/TransponderReply.msg
  msg/GliderTruth.msg)
# Step-master handshake of the simulated graph (lbl_nodes.sim_clock, lbl_nodes nodes): built,
# but not installed as .msg text, so message_definitions() lists only recorded messages.
set(SIM_SYNC_FILES
  msg/SimStep.msg
  msg/SimAck.msg
  srv/Interrogate.srv)
rosidl_generate_interfaces(${PROJECT_NAME} ${MSG_FILES} ${SIM_SYNC_FILES}
  DEPENDENCIES std_msgs)

# Pure-Python helpers, and a copy of the .msg text next to them for message_definitions().
install(FILES src/definitions.py DESTINATION "${PYTHON_INSTALL_DIR}/${PROJECT_NAME}")
install(FILES ${MSG_FILES} DESTINATION "${PYTHON_INSTALL_DIR}/${PROJECT_NAME}/msg")

ament_export_dependencies(rosidl_default_runtime)
ament_package()
