# What the SQPD nodes expect of franka_ros2 (FR3 with MoveIt config, v3.4.0 / Panda with v0.1.0):
#   joint trajectory topic:  /<arm_id>_arm_controller/joint_trajectory  (trajectory_msgs/JointTrajectory)
#   joint states:            /joint_states at >= 30 Hz, 7 arm joints (+ 2 finger joints)
# Set the SQPD nodes' `arm_id` parameter to match the robot (panda or fr3).
/**:
  ros__parameters:
    arm_id: fr3
