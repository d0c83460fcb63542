# The SQPD cell in containers (docker/README.md). From the repository root:
#   docker compose -f docker/compose.yaml --profile sim up --build
#   ROBOT_IP=172.16.0.2 SQPD_CALIBRATION=$PWD/my_hand_to_camera.yaml ACCEPT_K4A_EULA=yes \
#     docker compose -f docker/compose.yaml --profile real up --build
# Both use the host network (DDS discovery between the containers, the robot's FCI, RViz on the
# host) and the host's ROS_DOMAIN_ID.
name: sqpd

services:
  sim:
    profiles: [sim]
    build:
      context: ..
      dockerfile: docker/Dockerfile
      target: sim
    image: sqpd-cell:sim
    network_mode: host
    ipc: host
    environment:
      ROS_DOMAIN_ID: ${ROS_DOMAIN_ID:-0}
    command: [ros2, launch, sqpd_bringup, sim.launch.py]

  real:
    profiles: [real]
    build:
      context: ..
      dockerfile: docker/Dockerfile
      target: real
      args:
        ACCEPT_K4A_EULA: ${ACCEPT_K4A_EULA:-no}
    image: sqpd-cell:real
    network_mode: host
    ipc: host
    # The Kinect on USB, the GPU (/dev/dri) for the depth engine's OpenGL context; libfranka's
    # 1 kHz loop wants real-time scheduling and locked memory (as franka_ros2's own compose file).
    privileged: true
    cap_add: [SYS_NICE]
    ulimits:
      rtprio: 99
      rttime: -1
      memlock: 8428281856
    volumes:
      - /dev:/dev
      - /tmp/.X11-unix:/tmp/.X11-unix:ro
      - ${SQPD_CALIBRATION:-../ros2_ws/src/sqpd_bringup/config/hand_to_camera.example.yaml}:/calibration/hand_to_camera.yaml:ro
    environment:
      ROS_DOMAIN_ID: ${ROS_DOMAIN_ID:-0}
      DISPLAY: ${DISPLAY:-:0}
    command:
      - ros2
      - launch
      - sqpd_bringup
      - real.launch.py
      - arm_id:=fr3
      - robot_ip:=${ROBOT_IP:-}
      - hand_to_camera_file:=/calibration/hand_to_camera.yaml
      - camera_mode:=${CAMERA_MODE:-NFOV_2X2BINNED}
      - table_z:=${TABLE_Z:-}
