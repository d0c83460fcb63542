# Parameters of the SQPD cell nodes, in `node_name: ros__parameters:` form.
# Pass with `ros2 run sqpd_ros <exe> --ros-args --params-file sqpd_params.yaml`.
dynamics_server:
  ros__parameters:
    backend: sqpdnet         # sqpdnet | mlp | pybullet | static
    checkpoint: ""           # sqpdnet/mlp weights; "" = the checkpoint shipped in sqpd_core/assets
    precision: float32       # float32 | bfloat16 (faster on CPUs with AMX)
    num_threads: 1           # torch threads; 1 avoids stalls when other nodes share the CPU
    table_z: 0.243           # table top height in the base frame [m]; measure it on the real cell
    max_objects: 16          # largest scene accepted per request (N)
    max_action_rows: 20000   # largest K*H accepted per request
