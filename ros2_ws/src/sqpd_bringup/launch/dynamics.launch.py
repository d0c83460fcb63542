"""Start the dynamics prediction service with the cell's parameter file (full ROS install only)."""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, SetEnvironmentVariable
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from sqpd_bringup.cell_graph import fastdds_profile


def generate_launch_description() -> LaunchDescription:
    share = get_package_share_directory("sqpd_bringup")
    default_params = os.path.join(share, "config", "sqpd_params.yaml")
    return LaunchDescription([
        SetEnvironmentVariable(*fastdds_profile(share, dict(os.environ))),
        DeclareLaunchArgument("params_file", default_value=default_params,
                              description="parameter YAML for the SQPD nodes"),
        Node(package="sqpd_ros", executable="dynamics_server", name="dynamics_server",
             parameters=[LaunchConfiguration("params_file")], output="screen"),
    ])
