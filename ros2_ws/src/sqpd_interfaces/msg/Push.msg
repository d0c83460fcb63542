# One push primitive (appendix D.1 of the SQPD-Net paper), in the robot base frame.
# The gripper tip moves to `start`, descends, travels `distance` along the planar direction `yaw`, retreats.
geometry_msgs/Point start        # push start point of the gripper tip [m], base frame
float64 yaw                      # push direction: angle of (cos yaw, sin yaw, 0) in the base frame [rad]
float64 distance                 # push length along the direction [m], > 0; push_executor refuses more than its max_push_distance (0.10 m)
