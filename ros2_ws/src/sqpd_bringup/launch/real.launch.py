"""The SQPD cell on the real Franka FR3 + wrist Azure Kinect (full ROS 2 install with the
drivers: the `real` image of docker/).

    ros2 launch sqpd_bringup real.launch.py robot_ip:=<FR3 IP> hand_to_camera_file:=<YAML>
        [camera_mode:=NFOV_2X2BINNED] [table_z:=<m>] [use_fake_hardware:=false] [rviz:=false]
        [live_view:=false]

Starts, in place of the simulation:

* franka_bringup's franka.launch.py (robot_type = arm_id, the gripper loaded, /joint_states
  merged from franka/joint_states and franka_gripper/joint_states at 60 Hz) with this package's
  config/fr3_controllers.yaml, and spawns ``<arm_id>_arm_controller``, the
  joint_trajectory_controller whose ``/<arm_id>_arm_controller/joint_trajectory`` topic
  push_executor publishes to;
* the Azure Kinect driver's node (run directly: its driver.launch.py would also publish a
  robot_description that collides with the Franka one) with config/azure_kinect.yaml, at the
  root namespace, so it publishes /points2 in depth_camera_link as the simulation does;
* sqpd_franka_adapter's gripper_adapter: the cell's MoveGripper action on /sqpd/gripper/move,
  served by franka_gripper's /franka_gripper/move and /franka_gripper/grasp; push_executor's
  gripper_action points at it;

and the cell's nodes as in sim.launch.py (no sim_bridge), with the calibrated hand_to_camera.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import (
    DeclareLaunchArgument,
    IncludeLaunchDescription,
    OpaqueFunction,
    SetEnvironmentVariable,
)
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare
from sqpd_bringup.cell_graph import (
    cell_nodes,
    fastdds_profile,
    parse_bool,
    parse_cell_args,
    viewer_node,
)

SHARE = get_package_share_directory("sqpd_bringup")
#: The cell's MoveGripper action on the real cell (served by sqpd_franka_adapter).
GRIPPER_ACTION = "/sqpd/gripper/move"
#: Depth modes of the Azure Kinect driver's depth_mode parameter.
CAMERA_MODES = ["NFOV_2X2BINNED", "NFOV_UNBINNED", "WFOV_2X2BINNED", "WFOV_UNBINNED"]
ARGUMENTS = [
    DeclareLaunchArgument(
        "arm_id", default_value="fr3", choices=["fr3"],
        description="arm prefix of joints, frames and the controller; franka_ros2 on Jazzy "
                    "(v3.x) drives the FR3 only (a Panda on system 4.x needs franka_ros2 "
                    "v0.1.0 on Humble)"),
    DeclareLaunchArgument(
        "robot_ip", description="hostname or IP address of the FR3's control unit (FCI)"),
    DeclareLaunchArgument(
        "hand_to_camera_file",
        description="hand-eye calibration YAML of the wrist camera: depth_camera_link in "
                    "fr3_hand (format: config/hand_to_camera.example.yaml)"),
    DeclareLaunchArgument(
        "camera_mode", default_value="NFOV_2X2BINNED", choices=CAMERA_MODES,
        description="Azure Kinect depth mode; NFOV_2X2BINNED (320x288) is what the simulated "
                    "camera renders and the models were evaluated on"),
    DeclareLaunchArgument(
        "table_z", default_value="",
        description="table top height in fr3_link0 [m], measured on the cell, for every node "
                    "that has table_z; empty: params_file's"),
    DeclareLaunchArgument(
        "use_sim_time", default_value="false", choices=["true", "false"],
        description="every node on /clock; false (the real cell): the system clock"),
    DeclareLaunchArgument(
        "use_fake_hardware", default_value="false", choices=["true", "false"],
        description="franka_bringup without a robot (mock joints and gripper states); the "
                    "camera and the cell's nodes still start"),
    DeclareLaunchArgument(
        "params_file", default_value=os.path.join(SHARE, "config", "sqpd_params.yaml"),
        description="parameter YAML of every SQPD node"),
    DeclareLaunchArgument(
        "rviz", default_value="false", choices=["true", "false"],
        description="start RViz with rviz/sqpd.rviz (cloud, segments, superquadrics, poses)"),
    DeclareLaunchArgument(
        "live_view", default_value="false", choices=["true", "false"],
        description="start live_view: the cell in a browser (rerun's web viewer on port 9090; "
                    "the node logs the URL)"),
]


def _drivers(arm_id: str, arg) -> list:
    """franka_bringup with the cell's controllers, the arm controller's spawner, the camera
    node and the gripper adapter."""
    franka = IncludeLaunchDescription(
        PythonLaunchDescriptionSource(PathJoinSubstitution(
            [FindPackageShare(package="franka_bringup"), "launch", "franka.launch.py"])),
        launch_arguments={
            "robot_type": arm_id,
            "robot_ip": arg("robot_ip"),
            "load_gripper": "true",
            "use_fake_hardware": arg("use_fake_hardware"),
            "joint_state_rate": "60",
            "controllers_yaml": os.path.join(SHARE, "config", f"{arm_id}_controllers.yaml"),
        }.items())
    spawner = Node(package="controller_manager", executable="spawner",
                   arguments=[f"{arm_id}_arm_controller", "--controller-manager",
                              "/controller_manager"], output="screen")
    camera = Node(package="azure_kinect_ros_driver", executable="node",
                  name="k4a_ros_device_node",
                  parameters=[os.path.join(SHARE, "config", "azure_kinect.yaml"),
                              {"depth_mode": arg("camera_mode")}], output="screen")
    gripper = Node(package="sqpd_franka_adapter", executable="gripper_adapter",
                   name="gripper_adapter",
                   parameters=[{"action": GRIPPER_ACTION, "gripper": "/franka_gripper"}],
                   output="screen")
    return [franka, spawner, camera, gripper]


def _cell(context):
    def arg(name: str) -> str:
        return LaunchConfiguration(name).perform(context)

    args = parse_cell_args({"arm_id": arg("arm_id"), "use_sim_time": arg("use_sim_time"),
                            "hand_to_camera_file": arg("hand_to_camera_file"),
                            "table_z": arg("table_z"), "gripper_action": GRIPPER_ACTION})
    params_file = arg("params_file")
    actions = _drivers(args.arm_id, arg)
    actions += [Node(package=spec.package, executable=spec.executable, name=spec.name,
                     parameters=[params_file, spec.overrides], output="screen")
                for spec in cell_nodes(args, simulated=False)]
    if parse_bool("live_view", arg("live_view")):
        viewer = viewer_node(args)
        actions.append(Node(package=viewer.package, executable=viewer.executable,
                            name=viewer.name, parameters=[params_file, viewer.overrides],
                            output="screen"))
    if parse_bool("rviz", arg("rviz")):
        actions.append(Node(package="rviz2", executable="rviz2", name="rviz2",
                            arguments=["--display-config",
                                       os.path.join(SHARE, "rviz", "sqpd.rviz"),
                                       "--fixed-frame", f"{args.arm_id}_link0"]))
    return actions


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([SetEnvironmentVariable(*fastdds_profile(SHARE, dict(os.environ))),
                              *ARGUMENTS, OpaqueFunction(function=_cell)])
