# Hand-eye calibration of the wrist camera: the pose of the Azure Kinect's depth frame
# (depth_camera_link: x right, y down, z forward) in the Franka Hand frame (<arm_id>_hand).
# Replace the numbers by your calibration (e.g. an eye-in-hand calibration of a marker board)
# and pass the file to the launch files:
#   ros2 launch sqpd_bringup real.launch.py robot_ip:=<ip> hand_to_camera_file:=/path/to/it.yaml
# The launch files check the frame names; the nodes refuse a non-unit quaternion at start.
# These values are the simulated cell's nominal mount (sqpd_params.yaml hand_to_camera).
parent_frame: fr3_hand          # <arm_id>_hand: fr3_hand on the real FR3, panda_hand in the sim
child_frame: depth_camera_link
translation: {x: 0.07, y: 0.0, z: 0.03}          # [m], in the hand frame
rotation: {x: 0.0, y: 0.0, z: 0.0, w: 1.0}       # unit quaternion (x, y, z, w)
