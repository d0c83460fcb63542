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
    max_work: 30000          # compute budget: largest K*H*N (object-steps) per request, 1..1e8; above: refused
    slice_work: 1500         # object-steps per compute slice, 1..1e8; requests take turns slice by slice
    max_pending: 16          # most requests queued or computing, 1..1024; more are refused as busy

sim_bridge:
  ros__parameters:
    arm_id: panda            # joint/frame/topic prefix; the simulated URDF has panda_* joints
    domain: train            # cell physics + camera profile: train (the training cell) | shifted (held-out other cell)
    object_set: known        # object library of the initial scene: known | unknown
    num_objects: 2           # objects in the initial scene, 1..18
    seed: 0                  # seed of the initial scene, 0..2147483647
    tick_rate: 60.0          # physics ticks per second [Hz], must divide the 240 Hz physics rate
    camera_rate: 5.0         # /points2, camera_info, /sim/object_poses [Hz], 0.1..30, <= tick_rate
    real_time_factor: 1.0    # sim seconds per wall second the tick timer aims at, 0..100; 0 = flat out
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
    table_z: 0.243           # table top height, base frame [m], -1.0..1.5: both methods rest objects on it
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

mpc_planner:
  ros__parameters:
    arm_id: panda            # panda | fr3: /sqpd/objects in <arm_id>_link0; the grasp IK's arm
    planner: model           # model: MPC over /sqpd/predict_push | random: a random collision-free push
    max_samples: 2000        # largest num_samples a RunTask goal may ask for, 1..100000
    num_samples: 100         # sequences per MPC step of a goal that says 0 (appendix D.3), <= max_samples
    max_steps_limit: 100     # largest max_steps a goal may ask for, 1..10000
    max_steps: 10            # pushes of a goal that says 0 (appendix D.3), <= max_steps_limit
    max_horizon: 5           # largest horizon a goal may ask for, 1..20
    seed: 0                  # MPC draws: goal i of the node's life uses default_rng([seed, i])
    table_z: 0.243           # table top height, base frame [m], -1.0..1.5
    perception_timeout: 30.0  # longest wait for a fresh /sqpd/objects [s, wall], 0.1..3600
    observation_delay: 0.2   # an observation counts when stamped this long after a push [s, node clock]
    prediction_timeout: 30.0  # a PredictPush request unanswered this long is sent again [s, wall]
    server_timeout: 30.0     # longest wait for a service / action server to appear [s, wall]
    execution_timeout: 300.0  # longest wait for a push or grasp result [s, wall], 1..36000
    push_heights: 2          # push heights sampled, 0.048 m apart from the table: 2 = 0 and 4.8 cm, 1..5
    stuck_horizon: 3         # interactive moving, no push predicted to lower the cost: longer sequences up to this, 0..20
    prediction_attempts: 3   # PredictPush requests before a run fails (dynamics_unavailable), 1..100
    perception_retries: 3    # observations in a row with another object count before a run fails
    max_execution_failures: 3  # failed pushes in a row that moved the scene before a run fails, 1..100
    max_push_refusals: 20    # refused pushes in a row (nothing moved) replaced by the next best, 0..1000
    execute_grasp: true      # grasping: execute the found grasp on /sqpd/execute_grasp
    grasp_force: 20.0        # grasp force [N], 0.1..140
    grasp_attempts: 4        # valid grasps tried in turn while the executor refuses them before any motion, 1..20
    grasp_neighbour_margin: 0.01  # grasping: room kept to the target's recognised neighbours beyond the target's [m], 0..0.05

push_executor:
  ros__parameters:
    arm_id: panda            # panda | fr3: joints <arm_id>_joint1..7, their limits, /<arm_id>_arm_controller/joint_trajectory
    table_z: 0.243           # table top height, base frame [m], -1.0..1.5: the safety envelope's floor
    goal_tolerance: 0.01     # a trajectory succeeded when every arm joint is within this of its end [rad], 1e-4..0.5
    timeout_margin: 5.0      # a trajectory fails this long after its planned duration [s, node clock], 0.1..600
    max_joint_state_age: 0.5  # no motion starts, and a running one stops, on /joint_states older than this [s, node clock], 0.001..60
    gripper_action: /sim/gripper/move  # MoveGripper server; on the real cell a franka_gripper adapter
    # Joints a push returns to [rad]: the camera capture pose (sqpd_core.cell.DEFAULT_CAPTURE_JOINTS).
    home_joints: [0.0, -0.67, 0.0, -0.86, 0.0, 0.6, 0.7854]
    return_home: true        # a push ends with a move back to home_joints
    max_push_distance: 0.1   # longest push accepted [m], 0.001..0.5 (the models know 0.1 only)
    push_speed: 0.05         # tool speed along the push line [m/s], 0.005..0.5 (the training data's: 0.05)
    gripper_speed: 0.05      # finger speed of every gripper goal [m/s], 0.001..0.2
    min_hold_width: 0.005    # a grasp holds something when the fingers stop at least this far apart [m], 0..0.05
    feedback_period: 0.1     # shortest interval between two feedback messages of a goal [s, node clock], 0..10
    refusal_log_period: 5.0  # one log line per kind of refusal per this period [s], 0..3600

live_view:
  ros__parameters:
    arm_id: panda            # the clouds and objects are in frame <arm_id>_link0
    web_port: 9090           # HTTP port of the web viewer: open http://<host>:9090
    grpc_port: 9876          # port of the recording stream the viewer connects to
    memory_limit: 512MiB     # most recording data kept for late viewers; oldest dropped first
    mesh_resolution: 8       # superquadric mesh lattice segments per axis, 1..64
    max_points: 65536        # largest cloud accepted (height x width), 1..1e7
    refusal_log_period: 5.0  # a refusal reason is logged at most once per this period [s]
