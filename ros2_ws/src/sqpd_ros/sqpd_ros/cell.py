"""cell: the whole SQPD cell in one process, each node on its own executor thread.

``cell`` runs sim_bridge, cloud_preprocessor, segmentation, recognition, dynamics_server,
push_executor and mpc_planner (and live_view with ``--live-view``) in one process, in that
order. Every node keeps its name, topics, services, actions and parameters, so
``--ros-args --params-file sqpd_params.yaml`` configures each from its own section, exactly as
the per-node executables (``ros2 run sqpd_ros <node>``) are configured; the graph seen over DDS
is the same. Each node spins on its own single-threaded executor (:func:`runner.run_nodes`), so
a node that blocks in a callback stalls no other.

On the real cell, ``--without sim_bridge`` leaves the arm and camera to their drivers.

    cell [--without NODE ...] [--live-view] [--ros-args --params-file FILE ...]
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable

from rclpy.node import Node

from sqpd_ros.runner import run_nodes

#: Node name -> (module, class) of every node the cell can run, in start order.
CELL_NODE_CLASSES = {
    "sim_bridge": ("sqpd_ros.sim_bridge_node", "SimBridge"),
    "cloud_preprocessor": ("sqpd_ros.cloud_preprocessor", "CloudPreprocessor"),
    "segmentation": ("sqpd_ros.segmentation_node", "Segmentation"),
    "recognition": ("sqpd_ros.recognition_node", "Recognition"),
    "dynamics_server": ("sqpd_ros.dynamics_server", "DynamicsServer"),
    "push_executor": ("sqpd_ros.push_executor", "PushExecutor"),
    "mpc_planner": ("sqpd_ros.mpc_planner", "MPCPlanner"),
    "live_view": ("sqpd_ros.live_view", "LiveView"),
}
#: Nodes ``cell`` runs unless told otherwise.
DEFAULT_NODES = tuple(name for name in CELL_NODE_CLASSES if name != "live_view")


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="cell",
        description="Run the SQPD cell's nodes in one process (each on its own executor "
                    "thread); ROS arguments after --ros-args apply as to the per-node "
                    "executables, e.g. --ros-args --params-file sqpd_params.yaml.")
    p.add_argument("--without", action="append", default=[], choices=DEFAULT_NODES,
                   metavar="NODE", help="leave this node out (repeat for several), e.g. "
                   f"sim_bridge on the real cell; one of: {', '.join(DEFAULT_NODES)}")
    p.add_argument("--live-view", action="store_true",
                   help="also run live_view (the browser 3D view)")
    return p


def node_names(args: argparse.Namespace) -> list[str]:
    """The nodes to run, in start order."""
    names = [name for name in DEFAULT_NODES if name not in args.without]
    if args.live_view:
        names.append("live_view")
    return names


def factory(name: str) -> Callable[[], Node]:
    """The class of node ``name``, imported only when it runs (sim_bridge needs pybullet)."""
    module, cls = CELL_NODE_CLASSES[name]
    return getattr(importlib.import_module(module), cls)


def main(args: list[str] | None = None) -> None:
    argv = sys.argv if args is None else args
    # The cell's own options come before --ros-args (not rclpy's remove_ros_args: it reads
    # the parameter files, and run_nodes refuses an unreadable one with a clear line).
    own = argv[1:argv.index("--ros-args")] if "--ros-args" in argv else argv[1:]
    options = parser().parse_args(own)
    names = node_names(options)
    if not names:
        parser().error("every node was left out")
    run_nodes([factory(name) for name in names], argv)


if __name__ == "__main__":
    main()
