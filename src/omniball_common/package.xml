<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>omniball_common</name>
  <version>0.1.0</version>
  <description>What every omniball package shares: the CiA 301/402 vocabulary, the parameters several nodes declare, the joint message rule, thread naming, and the ROS plumbing (executors, intra-process hand-over, parameters, process set-up, diagnostics).</description>
  <maintainer email="omniball@example.com">omniball developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
