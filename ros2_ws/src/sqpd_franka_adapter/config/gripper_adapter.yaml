# Parameters of sqpd_franka_adapter's gripper_adapter, at their defaults (every parameter the
# node declares; tests/ros/test_launch_files.py keeps this file and the node equal). All are
# read once at start (read-only). real.launch.py sets action and gripper.
gripper_adapter:
  ros__parameters:
    action: /sqpd/gripper/move   # MoveGripper action served (push_executor's gripper_action)
    gripper: /franka_gripper     # franka_gripper node: <gripper>/move, /grasp, /joint_states
    max_width: 0.08              # widest opening a goal may ask for [m], 0.001..0.2 (the Franka Hand's stroke)
    max_speed: 0.1               # fastest opening rate a goal may ask for [m/s], 0.001..1.0
    width_timeout: 0.5           # longest wait after a goal for a finger joint state [s], 0..10
    refusal_log_period: 5.0      # one log line per kind of refusal per this period [s], 0..3600
