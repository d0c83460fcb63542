#!/usr/bin/env bash
# Source ROS 2 Jazzy, the drivers' workspace (the `real` image) and the SQPD cell (env.sh: its
# venv and ros2_ws), then run the command.
set -e
# shellcheck disable=SC1091
source /opt/ros/jazzy/setup.bash
if [ -f /opt/drivers_ws/install/setup.bash ]; then
  # shellcheck disable=SC1091
  source /opt/drivers_ws/install/setup.bash
fi
# shellcheck disable=SC1091
source /opt/sqpd/env.sh
exec "$@"
