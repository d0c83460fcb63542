#!/usr/bin/env bash
# Source ROS 2 Jazzy, the driver workspace (if mounted/built) and the SQPD workspace, then run the command.
set -e
source /opt/ros/jazzy/setup.bash
[ -f /opt/drivers_ws/install/setup.bash ] && source /opt/drivers_ws/install/setup.bash
source /opt/sqpd/ros2_ws/install/setup.bash
exec "$@"
