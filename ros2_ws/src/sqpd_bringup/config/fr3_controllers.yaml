# ros2_control controllers of the FR3 for real.launch.py, given to franka_bringup's
# franka.launch.py as its controllers_yaml (it replaces that package's controllers.yaml, whose
# example controllers the cell does not use). It declares what franka.launch.py spawns
# (joint_state_broadcaster, franka_robot_state_broadcaster) and fr3_arm_controller, the
# joint_trajectory_controller whose ~/joint_trajectory topic push_executor publishes to
# (/fr3_arm_controller/joint_trajectory). One `/**` block (any namespace), keyed by node name. The controller manager settings and the arm
# controller's interfaces and PD gains are the ones franka_ros2 v3.4.0 ships for the FR3 in
# franka_fr3_moveit_config/config/fr3_ros_controllers.yaml (the FR3 takes effort commands).
/**:
  controller_manager:
    ros__parameters:
      update_rate: 1000  # [Hz]
      thread_priority: 98
      overruns:
        manage: false
        print_warnings: false
      fr3_arm_controller:
        type: joint_trajectory_controller/JointTrajectoryController
      joint_state_broadcaster:
        type: joint_state_broadcaster/JointStateBroadcaster
      franka_robot_state_broadcaster:
        type: franka_robot_state_broadcaster/FrankaRobotStateBroadcaster
  fr3_arm_controller:
    ros__parameters:
      command_interfaces: [effort]
      state_interfaces: [position, velocity]
      joints: [fr3_joint1, fr3_joint2, fr3_joint3, fr3_joint4, fr3_joint5, fr3_joint6, fr3_joint7]
      gains:  # PD on the joint error, output effort [Nm]
        fr3_joint1: {p: 600.0, d: 30.0, i: 0.0, i_clamp: 1.0}
        fr3_joint2: {p: 600.0, d: 30.0, i: 0.0, i_clamp: 1.0}
        fr3_joint3: {p: 600.0, d: 30.0, i: 0.0, i_clamp: 1.0}
        fr3_joint4: {p: 600.0, d: 30.0, i: 0.0, i_clamp: 1.0}
        fr3_joint5: {p: 250.0, d: 10.0, i: 0.0, i_clamp: 1.0}
        fr3_joint6: {p: 150.0, d: 10.0, i: 0.0, i_clamp: 1.0}
        fr3_joint7: {p: 50.0, d: 5.0, i: 0.0, i_clamp: 1.0}
