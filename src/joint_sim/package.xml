<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>joint_sim</name>
  <version>0.1.0</version>
  <description>Simulation of a flexible, torque-controlled robot joint (BLDC motor, inverter, harmonic-drive gear with nonlinear stiffness and hysteresis, LuGre friction, link) with its sensors, inner current loop, torque controller and reference trajectories; runs offline at the 20 kHz PWM rate, faster than real time.</description>
  <maintainer email="joint-fdi@example.com">Joint FDI maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>joint_msgs_py</exec_depend>
  <exec_depend>joint_faults</exec_depend>


  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-catkin-pkg-modules</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
