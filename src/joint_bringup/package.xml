<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>joint_bringup</name>
  <version>0.1.0</version>
  <description>Bring-up of the joint graph: the launch file, the run_graph launcher (the same graph without ros2 launch) and the graph and FDI-node benchmarks. It depends on every package whose nodes it starts, and no package depends on it.</description>
  <maintainer email="joint-fdi@example.com">Joint FDI maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>joint_msgs_py</exec_depend>
  <exec_depend>joint_sim</exec_depend>
  <exec_depend>joint_faults</exec_depend>
  <exec_depend>joint_fdi</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-catkin-pkg-modules</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
