# syntax=docker/dockerfile:1
# SQPD cell images, two targets on ros:jazzy-ros-base (Ubuntu 24.04, ROS 2 Jazzy):
#   sim   the cell built by scripts/setup.sh on the image's ROS 2 (no pip wheels of ROS):
#         ros2 run sqpd_ros <node>, ros2 launch sqpd_bringup sim.launch.py
#   real  sim + franka_ros2 v3.4.0 (FR3) with libfranka, the Azure Kinect ROS driver with the
#         Sensor SDK 1.4.1, and sqpd_franka_adapter: ros2 launch sqpd_bringup real.launch.py
# Build from the repository root (docker/compose.yaml does the same):
#   docker build -f docker/Dockerfile --target sim -t sqpd-cell:sim .
#   docker build -f docker/Dockerfile --target real --build-arg ACCEPT_K4A_EULA=yes -t sqpd-cell:real .
# docker/README.md says what was verified without a Docker engine and what was not.

FROM ros:jazzy-ros-base AS sim
SHELL ["/bin/bash", "-o", "pipefail", "-c"]
ENV DEBIAN_FRONTEND=noninteractive
# ROS and Ubuntu packages are not version-pinned: the base image's tag and the ROS apt snapshot
# it was built from decide them (as franka_ros2's own Dockerfile does).
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends python3-venv python3-dev make \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/sqpd
COPY requirements requirements
COPY sqpd_core sqpd_core
COPY sim_bridge sim_bridge
COPY scripts scripts
COPY ros2_ws/src ros2_ws/src
COPY env.sh Makefile ./
# The ROS dependencies the manifests declare (rviz2, python3-yaml, ...; the real cell's
# conditional ones need SQPD_REAL_CELL=1), then scripts/setup.sh on the sourced Jazzy: a venv
# with the system site packages and requirements/python.txt (torch from the CPU index: the pinned
# version's +cpu build), colcon against /opt/ros/jazzy. sqpd_franka_adapter stays skipped
# (COLCON_IGNORE) until the real stage (franka_msgs, its dependency, is skipped here).
RUN apt-get update \
    && rosdep update --rosdistro jazzy \
    && rosdep install -y --rosdistro jazzy --ignore-src --from-paths ros2_ws/src \
         --skip-keys franka_msgs \
    && rm -rf /var/lib/apt/lists/* \
    && . /opt/ros/jazzy/setup.bash \
    && PIP_EXTRA_INDEX_URL=https://download.pytorch.org/whl/cpu PIP_NO_CACHE_DIR=1 scripts/setup.sh

COPY docker/entrypoint.sh /entrypoint.sh
ENTRYPOINT ["/entrypoint.sh"]
CMD ["ros2", "launch", "sqpd_bringup", "sim.launch.py"]


FROM sim AS real
SHELL ["/bin/bash", "-o", "pipefail", "-c"]
# The Azure Kinect Sensor SDK has Ubuntu 18.04 packages only; its users on 22.04/24.04 install the
# 18.04 .debs by hand, as here. libk4a's package asks to accept Microsoft's EULA for the
# proprietary depth engine (libdepthengine): the build does so only with ACCEPT_K4A_EULA=yes.
ARG ACCEPT_K4A_EULA=no
ARG K4A_POOL=https://packages.microsoft.com/ubuntu/18.04/prod/pool/main/libk
# hadolint ignore=DL3008
RUN if [ "$ACCEPT_K4A_EULA" != yes ]; then \
      echo "The real image installs Microsoft's Azure Kinect depth engine, whose EULA libk4a1.4" \
           "asks you to accept (docker/README.md): build with --build-arg ACCEPT_K4A_EULA=yes" >&2; \
      exit 1; fi \
    && apt-get update \
    && apt-get install -y --no-install-recommends curl ca-certificates libgl1 libegl1 libglx0 \
    && curl -fsSL -o /tmp/libk4a1.4.deb "$K4A_POOL/libk4a1.4/libk4a1.4_1.4.1_amd64.deb" \
    && curl -fsSL -o /tmp/libk4a1.4-dev.deb "$K4A_POOL/libk4a1.4-dev/libk4a1.4-dev_1.4.1_amd64.deb" \
    && echo "libk4a1.4 libk4a1.4/accepted-eula-hash string 0f5d5c5de396e4fee4c0753a21fee0c1ed726cf0316204edda484f08cb266d76" \
       | debconf-set-selections \
    && echo "libk4a1.4 libk4a1.4/accept-eula boolean true" | debconf-set-selections \
    && apt-get install -y --no-install-recommends /tmp/libk4a1.4.deb /tmp/libk4a1.4-dev.deb \
    && rm -rf /var/lib/apt/lists/* /tmp/libk4a1.4*.deb

# The drivers from source at the versions of docker/drivers.repos: franka_ros2 v3.4.0 with what
# its dependency.repos pins for these packages (libfranka 0.20.5, franka_description 2.8.0) and
# ros2_control's jazzy branch with franka_ros2's manage_overruns patch (its franka_entrypoint.sh
# applies it; the build stops if it neither applies nor is already upstream), and
# the Azure Kinect driver's humble branch, whose one Jazzy incompatibility is patched here:
# cv_bridge/cv_bridge.h is gone on Jazzy (cv_bridge.hpp). Only what franka_bringup,
# franka_gripper and azure_kinect_ros_driver need is resolved (rosdep) and built (colcon);
# rosdep's K4A key (the SDK) is the .debs above. The JTC comes from apt, as in franka_ros2's image.
WORKDIR /opt/drivers_ws
COPY docker/drivers.repos drivers.repos
# hadolint ignore=DL3008,SC2046
RUN vcs import --recursive --input drivers.repos src \
    && patch=/opt/drivers_ws/src/franka_ros2/patches/manage_overruns.patch \
    && { git -C src/ros2_control apply "$patch" \
         || git -C src/ros2_control apply --reverse --check "$patch"; } \
    && sed -i 's|#include <cv_bridge/cv_bridge.h>|#include <cv_bridge/cv_bridge.hpp>|' \
         src/Azure_Kinect_ROS_Driver/src/k4a_ros_device.cpp \
    && . /opt/ros/jazzy/setup.bash \
    && apt-get update \
    && rosdep install -y --rosdistro jazzy --ignore-src --skip-keys K4A --from-paths \
         $(colcon list --paths-only --packages-up-to franka_bringup franka_gripper azure_kinect_ros_driver) \
    && apt-get install -y --no-install-recommends ros-jazzy-joint-trajectory-controller \
    && rm -rf /var/lib/apt/lists/* \
    && colcon build --packages-up-to franka_bringup franka_gripper azure_kinect_ros_driver \
         --cmake-args -DCMAKE_BUILD_TYPE=Release -DBUILD_TESTING=OFF \
    && rm -rf build log

# The gripper adapter needs franka_msgs: build the cell again on top of the drivers, with it.
# SQPD_REAL_CELL=1 makes rosdep check sqpd_bringup's real-cell dependencies too; the drivers'
# packages count as installed (--ignore-src looks at the sourced AMENT_PREFIX_PATH).
WORKDIR /opt/sqpd
RUN rm ros2_ws/src/sqpd_franka_adapter/COLCON_IGNORE \
    && . /opt/ros/jazzy/setup.bash \
    && . /opt/drivers_ws/install/setup.bash \
    && apt-get update \
    && SQPD_REAL_CELL=1 rosdep install -y --rosdistro jazzy --ignore-src --from-paths ros2_ws/src \
    && rm -rf /var/lib/apt/lists/* \
    && scripts/setup.sh

CMD ["bash"]
