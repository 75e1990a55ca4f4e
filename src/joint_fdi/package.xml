<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>joint_fdi</name>
  <version>0.1.0</version>
  <description>Fault detection and isolation for a flexible robotic joint from measured signals and the controller command only: limit checks, parameter estimation, observers, parity equations, sensor isolation, thresholds, bag replay and a ROS 2 node publishing verdicts as diagnostics.</description>
  <maintainer email="joint-fdi@example.com">Joint FDI maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>joint_msgs_py</exec_depend>
  <!-- evaluation only (detection table, calibration runs): simulated runs with injected faults -->
  <exec_depend>joint_sim</exec_depend>
  <exec_depend>joint_faults</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-catkin-pkg-modules</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
