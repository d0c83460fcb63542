# Parameters of the SQPD cell nodes, in `node_name: ros__parameters:` form.
# Pass with `ros2 run sqpd_ros <exe> --ros-args --params-file sqpd_params.yaml`.
dynamics_server:
  ros__parameters:
    backend: static          # dynamics model; see `sqpd_core.dynamics.available_backends()`
    table_z: 0.0             # table top height in the base frame [m]; measure it on the real cell
    max_objects: 16          # largest scene accepted per request (N)
    max_action_rows: 20000   # largest K*H accepted per request
