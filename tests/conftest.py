"""Shared pytest setup: keep every test run on its own DDS domain, localhost only."""

from __future__ import annotations

import os

# Separate concurrent test runs (and any other ROS graph on this machine) from each other.
# Set before any test imports rclpy; child processes inherit it.
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
