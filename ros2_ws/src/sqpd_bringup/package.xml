<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sqpd_bringup</name>
  <version>0.1.0</version>
  <description>Parameter YAML, launch files and RViz config of the SQPD cell (sim and real Franka + Azure Kinect).</description>
  <maintainer email="dev@sqpd.invalid">SQPD cell maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- What the launch files import and start (tests/ros/test_manifests.py checks this list). -->
  <exec_depend>sqpd_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>rviz2</exec_depend>

  <!-- real.launch.py only: the drivers of the real cell and the gripper adapter. None is
       released for Jazzy through rosdep, so they are conditional: rosdep and colcon consider
       them only with SQPD_REAL_CELL=1 in the environment (the `real` image of docker/ builds
       them from source). -->
  <exec_depend condition="$SQPD_REAL_CELL == 1">franka_bringup</exec_depend>
  <exec_depend condition="$SQPD_REAL_CELL == 1">controller_manager</exec_depend>
  <exec_depend condition="$SQPD_REAL_CELL == 1">azure_kinect_ros_driver</exec_depend>
  <exec_depend condition="$SQPD_REAL_CELL == 1">sqpd_franka_adapter</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
