# azure_kinect_ros_driver parameters pinned for the SQPD cell (the node defaults and driver.launch.py
# defaults differ: every value that matters is set explicitly here).
# Run:  ros2 run azure_kinect_ros_driver node --ros-args --params-file azure_kinect.yaml
k4a_ros_device_node:
  ros__parameters:
    depth_enabled: true
    depth_mode: NFOV_2X2BINNED      # 320x288, the mode the sim bridge renders
    color_enabled: false
    point_cloud: true               # /points2: organized xyz, float32, point_step 16, depth_camera_link
    rgb_point_cloud: false
    point_cloud_in_depth_frame: true
    fps: 15
    rescale_ir_to_mono8: false
    imu_rate_target: 0
