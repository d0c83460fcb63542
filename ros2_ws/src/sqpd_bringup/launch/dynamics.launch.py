"""Start the dynamics prediction service with the cell's parameter file (full ROS install only)."""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    default_params = os.path.join(get_package_share_directory("sqpd_bringup"), "config",
                                  "sqpd_params.yaml")
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=default_params,
                              description="parameter YAML for the SQPD nodes"),
        Node(package="sqpd_ros", executable="dynamics_server", name="dynamics_server",
             parameters=[LaunchConfiguration("params_file")], output="screen"),
    ])
