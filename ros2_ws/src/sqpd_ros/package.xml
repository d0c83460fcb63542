<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sqpd_ros</name>
  <version>0.1.0</version>
  <description>SQPD cell nodes: thin adapters from ROS 2 messages to sqpd_core calls and back.</description>
  <maintainer email="dev@sqpd.invalid">SQPD cell maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>sqpd_interfaces</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
