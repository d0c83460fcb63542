<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sqpd_ros</name>
  <version>0.1.0</version>
  <description>SQPD cell nodes: thin adapters from ROS 2 messages to sqpd_core calls and back.</description>
  <maintainer email="dev@sqpd.invalid">SQPD cell maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every top-level module the package's Python imports (tests/ros/test_manifests.py checks
       this list against an import scan). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>sqpd_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>ament_index_python</exec_depend>

  <!-- Not resolvable by rosdep (pip only): the project's own Python packages sqpd_core and
       sim_bridge (pip install -e of the repository's sqpd_core/ and sim_bridge/), and what they
       pull in: torch, pybullet, open3d, pin (pinocchio), scipy, tqdm, matplotlib; and
       rerun-sdk (live_view), selenium (sqpd_ros.browser, with Debian's chromium) and rosbags
       (sqpd record's rosbag2 MCAP writer). Install them,
       pinned, from requirements/python.txt (`make setup` does). -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
