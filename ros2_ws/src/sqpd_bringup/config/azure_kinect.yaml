# azure_kinect_ros_driver parameters pinned for the SQPD cell. The node's defaults and those of
# the driver's own driver.launch.py differ (the launch file gives a 2048x1536 colour cloud in
# rgb_camera_link), so every value that matters is set here. Every key is one the driver's node
# declares (humble branch, src/k4a_ros_device.cpp; tests/ros/test_launch_files.py checks).
# real.launch.py loads this file and sets depth_mode from its camera_mode argument. By hand:
#   ros2 run azure_kinect_ros_driver node --ros-args --params-file azure_kinect.yaml
k4a_ros_device_node:
  ros__parameters:
    depth_enabled: true
    depth_mode: NFOV_2X2BINNED      # 320x288, the mode the simulated camera renders
    color_enabled: false
    point_cloud: true               # /points2: organized xyz, float32, point_step 16, depth_camera_link
    rgb_point_cloud: false
    point_cloud_in_depth_frame: true
    fps: 15                         # 5 | 15 | 30; WFOV_UNBINNED allows 5 and 15 only
    rescale_ir_to_mono8: false
    imu_rate_target: 0
