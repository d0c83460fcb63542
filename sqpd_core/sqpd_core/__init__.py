"""SQPD-Net science without ROS or PyBullet.

Subpackages: ``geometry`` (SE(3)/SE(2), pose decomposition T = C·U), ``superquadrics`` (implicit
function, radial distance, sampling, meshing), ``dynamics`` (push dynamics models and rollouts),
and ``pointcloud2`` (the sensor_msgs/PointCloud2 wire layout as plain numpy).

Conventions: SI units (m, rad), world = robot base frame with z up, quaternions (x, y, z, w).
This package never imports rclpy or pybullet (tests/test_layering.py enforces it).
"""
