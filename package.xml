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

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>poe_calibration_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-threadpoolctl</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!--
    Not available as rosdep keys; installed with pip (see requirements.txt / setup.py):
      rosbags  (pip: rosbags)  - reading and writing rosbag2 / MCAP bags
      mcap     (pip: mcap)     - low-level MCAP access
  -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
