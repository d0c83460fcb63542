"""The SQPD cell on the simulated Franka Panda + wrist Azure Kinect (full ROS 2 installs).

    ros2 launch sqpd_bringup sim.launch.py [use_sim_time:=true] [hand_to_camera_file:=FILE]
                                           [rviz:=true] [live_view:=true] [params_file:=FILE]

Starts sim_bridge (PyBullet: /points2, /joint_states, the arm's joint_trajectory topic, the
gripper action) and the cell's nodes: cloud_preprocessor, segmentation, recognition,
dynamics_server, push_executor, mpc_planner, each with the parameter file. Send a task with a
RunTask goal on /sqpd/run_task. `ros2 launch sqpd_bringup sim.launch.py --show-args` lists the
arguments.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, SetEnvironmentVariable
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from sqpd_bringup.cell_graph import (
    cell_nodes,
    fastdds_profile,
    parse_bool,
    parse_cell_args,
    viewer_node,
)

SHARE = get_package_share_directory("sqpd_bringup")
ARGUMENTS = [
    DeclareLaunchArgument(
        "arm_id", default_value="panda", choices=["panda"],
        description="arm prefix of joints, frames and the controller topic; the simulated "
                    "cell ships the Panda URDF only (the real FR3: real.launch.py)"),
    DeclareLaunchArgument(
        "use_sim_time", default_value="true", choices=["true", "false"],
        description="every node on sim_bridge's /clock (simulation time); false: the system "
                    "clock"),
    DeclareLaunchArgument(
        "hand_to_camera_file", default_value="",
        description="hand-eye calibration YAML (config/hand_to_camera.example.yaml shows the "
                    "format, parent_frame panda_hand) setting the simulated wrist camera's "
                    "mount and the cloud preprocessor's; empty: params_file's hand_to_camera"),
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


def _cell(context):
    def arg(name: str) -> str:
        return LaunchConfiguration(name).perform(context)

    args = parse_cell_args({"arm_id": arg("arm_id"), "use_sim_time": arg("use_sim_time"),
                            "hand_to_camera_file": arg("hand_to_camera_file")})
    params_file = arg("params_file")
    actions = [Node(package=spec.package, executable=spec.executable, name=spec.name,
                    parameters=[params_file, spec.overrides], output="screen")
               for spec in cell_nodes(args, simulated=True)]
    if parse_bool("live_view", arg("live_view")):
        viewer = viewer_node(args)
        actions.append(Node(package=viewer.package, executable=viewer.executable,
                            name=viewer.name, parameters=[params_file, viewer.overrides],
                            output="screen"))
    if parse_bool("rviz", arg("rviz")):
        actions.append(Node(package="rviz2", executable="rviz2", name="rviz2",
                            arguments=["--display-config",
                                       os.path.join(SHARE, "rviz", "sqpd.rviz"),
                                       "--fixed-frame", f"{args.arm_id}_link0"],
                            parameters=[{"use_sim_time": args.use_sim_time}]))
    return actions


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([SetEnvironmentVariable(*fastdds_profile(SHARE, dict(os.environ))),
                              *ARGUMENTS, OpaqueFunction(function=_cell)])
