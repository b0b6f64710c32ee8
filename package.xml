<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>poe_calibration</name>
  <version>0.1.0</version>
  <description>
    Kinematic calibration of serial robots with the product-of-exponentials (POE) model:
    identification from measured tool poses, a ROS 2 calibration node and a simulated robot.
  </description>
  <maintainer email="maintainer@example.com">poe_calibration maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every key resolves for Jazzy on ubuntu:noble (README, Building: rosdep). -->
  <!-- the nodes: rclpy, the messages they use, parameter descriptors, package:// paths -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>control_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>poe_calibration_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- launch/calibration.launch.py, launch/demo.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- the core, files, reports -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- reading and writing rosbag2 MCAP bags (pip) -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!--
    threadpoolctl (pip: threadpoolctl) has no rosdep key and is not declared: it is an
    optional accelerator. poe_calibration/core/blas.py keeps the core's thin products on
    one BLAS thread with it when it is importable and runs unchanged without it;
    requirements.txt and setup.py install it.
  -->

  <!-- the test suite: pytest; the tests read recorded bags with mcap / mcap_ros2 -->
  <test_depend>python3-pytest</test_depend>
  <test_depend>mcap-ros2-support</test_depend>
  <test_depend>rosgraph_msgs</test_depend>
  <test_depend>xacro</test_depend>
  <!-- the tests that drive the installed node with the ros2 command (skipped without it) -->
  <test_depend>ros2cli</test_depend>
  <test_depend>ros2interface</test_depend>
  <test_depend>ros2node</test_depend>
  <test_depend>ros2param</test_depend>
  <test_depend>ros2pkg</test_depend>
  <test_depend>ros2run</test_depend>
  <test_depend>ros2service</test_depend>
  <test_depend>ros2topic</test_depend>
  <test_depend>ros2launch</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
