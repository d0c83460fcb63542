<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sqpd_franka_adapter</name>
  <version>0.1.0</version>
  <description>The SQPD cell's gripper action (sqpd_interfaces/action/MoveGripper) on the real Franka Hand: franka_gripper's ~/move and ~/grasp actions.</description>
  <maintainer email="dev@sqpd.invalid">SQPD cell maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every top-level module the package's Python imports (tests/ros/test_manifests.py checks
       this list). franka_msgs comes with franka_ros2 (built from source in the `real` image of
       docker/); without it colcon skips this package (COLCON_IGNORE). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>action_msgs</exec_depend>
  <exec_depend>franka_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>sqpd_interfaces</exec_depend>
  <exec_depend>sqpd_ros</exec_depend>

  <!-- Not resolvable by rosdep (pip only): sqpd_core (pip install -e of the repository's
       sqpd_core/, pinned dependencies in requirements/python.txt). -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
