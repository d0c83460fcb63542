"""Shared pytest setup: every test run gets its own DDS domain, localhost only.

The domain id is derived from this pytest process's pid (1 + pid mod 232, within Fast DDS's
valid 0-232) and *replaces* any ROS_DOMAIN_ID inherited from the environment, so a shell that
exports one (or a second test run started from it) never shares a graph with this run. It is set
before any test imports rclpy; the node processes the tests start inherit it.
"""

from __future__ import annotations

import os

os.environ["ROS_DOMAIN_ID"] = str(1 + os.getpid() % 232)
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_STATIC_PEERS", None)
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
