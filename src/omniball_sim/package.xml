<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>omniball_sim</name>
  <version>0.1.0</version>
  <description>Virtual CAN simulator: two emulated CiA 402 drives, DC motors and platform physics; validation of the paper.</description>
  <maintainer email="omniball@example.com">omniball developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>omniball_common</exec_depend>
  <exec_depend>omniball_kinematics</exec_depend>
  <exec_depend>omniball_dynamics</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-can</exec_depend>
  <!-- canopen is not packaged for Ubuntu 24.04: rosdep installs it with pip -->
  <exec_depend>canopen-pip</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
