# SQPD cell image for the real robot cell (and for `ros2 run` / `ros2 launch`, which the pip-wheel
# ROS install lacks). Build from the repository root:
#   docker build -f docker/Dockerfile -t sqpd-cell .
# The real drivers (franka_ros2, azure_kinect_ros_driver) are built from source in their own
# workspace by docker/drivers.repos; see docker/README.md for the pinned versions and the commands.
FROM ros:jazzy-ros-base

ARG DEBIAN_FRONTEND=noninteractive
RUN apt-get update && apt-get install -y --no-install-recommends \
      python3-pip python3-venv python3-colcon-common-extensions libusb-1.0-0 \
      ros-jazzy-launch-ros ros-jazzy-ros2launch ros-jazzy-tf2-ros ros-jazzy-rviz2 \
      ros-jazzy-joint-state-publisher ros-jazzy-robot-state-publisher \
    && rm -rf /var/lib/apt/lists/*

# Python dependencies of sqpd_core / sim_bridge. torch from the CPU index (no CUDA in this image).
# The ROS 2 wheels of requirements/ros.txt are NOT installed here: the image has ROS 2 Jazzy itself.
WORKDIR /opt/sqpd
COPY requirements/python.txt requirements/python.txt
RUN grep -vE '^(colcon|empy|lark|catkin-pkg|setuptools)' requirements/python.txt > /tmp/req.txt \
    && pip3 install --break-system-packages --index-url https://download.pytorch.org/whl/cpu \
         torch==2.13.0 \
    && pip3 install --break-system-packages -r /tmp/req.txt

COPY sqpd_core sqpd_core
COPY sim_bridge sim_bridge
RUN pip3 install --break-system-packages --no-deps -e sqpd_core -e sim_bridge

COPY ros2_ws/src ros2_ws/src
RUN . /opt/ros/jazzy/setup.sh && cd ros2_ws && colcon build --symlink-install

COPY docker/entrypoint.sh /entrypoint.sh
COPY docker/config /opt/sqpd/docker/config
ENTRYPOINT ["/entrypoint.sh"]
CMD ["bash"]
