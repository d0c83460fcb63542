"""SQPD cell ROS 2 nodes. Each node converts messages once at the boundary (``conversions``)."""
