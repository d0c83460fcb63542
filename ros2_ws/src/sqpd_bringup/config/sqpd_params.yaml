# Parameters of the SQPD cell nodes, in `node_name: ros__parameters:` form: every parameter each
# node declares, at its default (tests/ros/test_node_lifecycle.py keeps this file and the nodes
# in step). Every parameter is read once at start (read-only); a value outside its range makes
# the node exit at start with one line naming it (`ros2 param describe` lists the ranges).
# Pass with `ros2 run sqpd_ros <exe> --ros-args --params-file sqpd_params.yaml`.
dynamics_server:
  ros__parameters:
    backend: sqpdnet         # sqpdnet | mlp | pybullet | static
    checkpoint: ""           # sqpdnet/mlp weights file; "" = the one shipped in sqpd_core/assets
    precision: auto          # auto | float32 | bfloat16; auto = bf16 where the device has it natively
    num_threads: 0           # torch threads, 0..256; 0 = every CPU the process may use
    device: cpu              # cpu | cuda (a CUDA build of torch and a GPU)
    table_z: 0.243           # table top height, base frame [m], -1.0..1.5; measure it on the cell
    max_objects: 16          # largest scene accepted per request (N), 1..64
    max_action_rows: 20000   # largest K*H accepted per request, 1..1000000

sim_bridge:
  ros__parameters:
    arm_id: panda            # joint/frame/topic prefix; the simulated URDF has panda_* joints
    object_set: known        # object library of the initial scene: known | unknown
    num_objects: 2           # objects in the initial scene, 1..18
    seed: 0                  # seed of the initial scene, 0..2147483647
    tick_rate: 60.0          # physics ticks per second [Hz], must divide the 240 Hz physics rate
    camera_rate: 5.0         # /points2, camera_info, /sim/object_poses [Hz], 0.1..30, <= tick_rate
    point_noise: true        # add the 1 mm point noise (appendix C.1) to /points2
    # Pose of depth_camera_link (optical frame) in the hand frame: x y z [m], qx qy qz qw
    # (unit quaternion). The simulated wrist mount; on the real cell the hand-eye calibration.
    hand_to_camera: [0.07, 0.0, 0.03, 0.0, 0.0, 0.0, 1.0]

cloud_preprocessor:
  ros__parameters:
    arm_id: panda            # panda | fr3: joints <arm_id>_joint1..7, output frame <arm_id>_link0
    camera_mount: wrist      # wrist: FK(hand) * hand_to_camera at the nearest joint state | static
    # Pose of the camera frame in the hand frame (wrist mount): x y z [m], qx qy qz qw; the same
    # convention and value as sim_bridge's hand_to_camera (on the real cell, the hand-eye calibration).
    hand_to_camera: [0.07, 0.0, 0.03, 0.0, 0.0, 0.0, 1.0]
    # Pose of the camera frame in the base frame (static mount only): x y z [m], qx qy qz qw.
    base_to_camera: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    camera_frame: depth_camera_link  # frame_id every /points2 cloud must carry
    table_z: 0.243           # table top height, base frame [m], -1.0..1.5: the table fit's prior
    num_points: 2048         # points per /sqpd/scene_cloud, 1..65536 (0 when no objects)
    seed: 0                  # seed of the RANSAC and resampling draws, 0..2147483647
    max_points: 2000000      # largest /points2 accepted (height x width), 1..100000000
    joint_state_buffer: 120  # joint states kept to match clouds to (2 s at 60 Hz), 1..100000
    max_joint_state_age: 0.05  # largest |cloud - joint state| stamp difference [s], 0..10
    joint_state_wait: 0.2    # longest a cloud waits for a joint state at or after it [s], 0..10
    refusal_log_period: 5.0  # one log line per kind of refusal per this period [s], 0..3600

segmentation:
  ros__parameters:
    arm_id: panda            # panda | fr3: every /sqpd/scene_cloud must be in <arm_id>_link0
    method: geometric        # geometric (locally convex connected patches, no training) | learned (DGCNN)
    checkpoint: ""           # learned method's weights; "" = the ones shipped in sqpd_core/assets
    table_z: 0.243           # table top height, base frame [m], -1.0..1.5: learned heights from it
    num_threads: 1           # torch threads of the learned method, 0..256; 0 = every usable CPU
    # Camera position in the base frame x y z [m] the normals are oriented to; roughly is enough
    # (default: the simulated cell's capture pose; on the real cell, the capture pose's camera).
    viewpoint: [0.06, 0.0, 0.96]
    max_points: 65536        # largest /sqpd/scene_cloud accepted (height x width), 1..10000000
    refusal_log_period: 5.0  # one log line per kind of refusal per this period [s], 0..3600

recognition:
  ros__parameters:
    arm_id: panda            # panda | fr3: every /sqpd/segmented_cloud must be in <arm_id>_link0
    method: geometric        # geometric (superquadric fit, no training) | learned (network)
    checkpoint: ""           # learned method's weights; "" = the ones shipped in sqpd_core/assets
    num_threads: 1           # torch threads of the learned method, 0..256; 0 = every usable CPU
    table_z: 0.243           # table top height, base frame [m], -1.0..1.5: where objects rest
    seed: 0                  # seed of the point subsampling (fit or network input), 0..2147483647
    max_points: 65536        # largest /sqpd/segmented_cloud accepted (height x width), 1..10000000
    mesh_resolution: 8       # marker mesh: lattice segments per axis (12 n^2 triangles), 1..64
    refusal_log_period: 5.0  # one log line per kind of refusal per this period [s], 0..3600
