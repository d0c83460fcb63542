<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sqpd_bringup</name>
  <version>0.1.0</version>
  <description>Parameter YAML and launch files of the SQPD cell (sim and real Franka + Azure Kinect).</description>
  <maintainer email="dev@sqpd.invalid">SQPD cell maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>sqpd_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
