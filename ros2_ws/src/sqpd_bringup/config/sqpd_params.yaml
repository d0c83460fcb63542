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
