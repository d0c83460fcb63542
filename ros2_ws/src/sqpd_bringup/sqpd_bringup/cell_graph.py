"""The SQPD cell's node graph as plain data: what sim.launch.py and real.launch.py start.

No launch or rclpy import: the launch files turn each :class:`NodeSpec` into a
``launch_ros.actions.Node``, and tests check the specs on a machine without ``launch``. Every
node loads the cell's parameter file (``config/sqpd_params.yaml``); a spec's ``overrides`` are
the few values the launch arguments set on top of it (later entries win in launch_ros).

Launch arguments arrive as strings; :func:`parse_cell_args` turns them into a validated
:class:`CellArgs` or raises :class:`LaunchArgumentError` naming the argument.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import yaml

#: The perception, dynamics, planning and execution nodes, in start order (executable = name).
CELL_NODES = ("cloud_preprocessor", "segmentation", "recognition", "dynamics_server",
              "push_executor", "mpc_planner")
#: Nodes whose ``arm_id`` parameter names the arm (joints, base frame, controller topic).
ARM_NODES = ("sim_bridge", "cloud_preprocessor", "segmentation", "recognition", "push_executor",
             "mpc_planner")
#: Nodes with a ``table_z`` parameter (the table top height in the base frame [m]).
TABLE_NODES = ("cloud_preprocessor", "segmentation", "recognition", "dynamics_server",
               "push_executor", "mpc_planner")
#: Nodes with a ``hand_to_camera`` parameter (the wrist camera mount).
CAMERA_MOUNT_NODES = ("sim_bridge", "cloud_preprocessor")
#: The frame a hand-eye calibration must end in: the Azure Kinect driver's depth frame.
CAMERA_FRAME = "depth_camera_link"
#: Package of every SQPD node executable.
NODES_PACKAGE = "sqpd_ros"
#: The browser 3D view: the launch files start it with live_view:=true (the cell runs without).
VIEWER_NODE = "live_view"
#: The variable Fast DDS 2.x (ROS 2 Jazzy) reads its default participant profile from.
FASTDDS_PROFILE_VARIABLE = "FASTRTPS_DEFAULT_PROFILES_FILE"
#: The cell's Fast DDS profile in the package's config/ (transports sized for point clouds).
FASTDDS_PROFILE_FILE = "fastdds.xml"
#: The same profile without shared memory, for a graph whose nodes may be restarted while the
#: others run (the fault tests; README, Troubleshooting).
FASTDDS_UDP_PROFILE_FILE = "fastdds_udp.xml"


def fastdds_profile(share_dir: str, environ: dict[str, str]) -> tuple[str, str]:
    """(variable, path) for the launched processes: the profile ``environ`` names already, else
    ``config/fastdds.xml`` under ``share_dir`` (the package's share directory)."""
    default = str(Path(share_dir) / "config" / FASTDDS_PROFILE_FILE)
    return FASTDDS_PROFILE_VARIABLE, environ.get(FASTDDS_PROFILE_VARIABLE, default)


class LaunchArgumentError(ValueError):
    """A launch argument (or the file it names) the cell cannot start with."""


@dataclass(frozen=True)
class CellArgs:
    """Resolved launch arguments.

    Attributes:
        arm_id: ``panda`` or ``fr3``: the prefix of joints, frames and the controller topic.
        use_sim_time: every node on the ``/clock`` topic (the simulation's) instead of the
            system clock.
        hand_to_camera: x y z [m] qx qy qz qw of ``depth_camera_link`` in ``<arm_id>_hand``
            (the hand-eye calibration), or None to keep the parameter file's value.
        table_z: table top height in the base frame [m], or None to keep the file's value.
        gripper_action: MoveGripper action the push executor sends gripper goals to, or None
            to keep the file's value (the simulation's gripper).
    """

    arm_id: str
    use_sim_time: bool
    hand_to_camera: tuple[float, ...] | None = None
    table_z: float | None = None
    gripper_action: str | None = None


@dataclass(frozen=True)
class NodeSpec:
    """One node process: ``ros2 run <package> <executable>`` named ``name``, with the cell's
    parameter file and then ``overrides`` (parameter name -> value)."""

    package: str
    executable: str
    name: str
    overrides: dict[str, object] = field(default_factory=dict)


def cell_nodes(args: CellArgs, *, simulated: bool) -> list[NodeSpec]:
    """The node graph of the cell: sim_bridge first when ``simulated``, then :data:`CELL_NODES`.

    Each node gets ``use_sim_time`` and those of ``arm_id``, ``table_z``, ``hand_to_camera``
    and ``gripper_action`` that it has and that ``args`` sets.
    """
    names = (("sim_bridge",) if simulated else ()) + CELL_NODES
    specs = []
    for name in names:
        overrides: dict[str, object] = {"use_sim_time": args.use_sim_time}
        if name in ARM_NODES:
            overrides["arm_id"] = args.arm_id
        if name in TABLE_NODES and args.table_z is not None:
            overrides["table_z"] = args.table_z
        if name in CAMERA_MOUNT_NODES and args.hand_to_camera is not None:
            overrides["hand_to_camera"] = list(args.hand_to_camera)
        if name == "push_executor" and args.gripper_action is not None:
            overrides["gripper_action"] = args.gripper_action
        specs.append(NodeSpec(NODES_PACKAGE, name, name, overrides))
    return specs


def viewer_node(args: CellArgs) -> NodeSpec:
    """live_view (rerun's browser view of the cell) with the arm and the clock of ``args``."""
    return NodeSpec(NODES_PACKAGE, VIEWER_NODE, VIEWER_NODE,
                    {"use_sim_time": args.use_sim_time, "arm_id": args.arm_id})


def parse_bool(name: str, text: str) -> bool:
    """A ``true`` / ``false`` launch argument (case-insensitive)."""
    value = text.strip().lower()
    if value not in ("true", "false"):
        raise LaunchArgumentError(f"launch argument {name}:={text!r}: expected true or false")
    return value == "true"


def parse_table_z(text: str) -> float | None:
    """The ``table_z`` launch argument: '' keeps the parameter file's value, else metres."""
    if not text.strip():
        return None
    try:
        value = float(text)
    except ValueError:
        raise LaunchArgumentError(f"launch argument table_z:={text!r}: expected a height in "
                                  "metres (the nodes accept -1.0..1.5)") from None
    if not math.isfinite(value):
        raise LaunchArgumentError(f"launch argument table_z:={text!r}: not finite")
    return value


def load_hand_to_camera(path: str | Path, arm_id: str) -> tuple[float, ...]:
    """The wrist camera mount from a hand-eye calibration YAML (see
    ``config/hand_to_camera.example.yaml``): x y z [m] qx qy qz qw of ``depth_camera_link`` in
    ``<arm_id>_hand``.

    The file must name ``parent_frame: <arm_id>_hand`` and ``child_frame: depth_camera_link``
    and give ``translation: {x, y, z}`` and ``rotation: {x, y, z, w}`` as finite numbers. The
    nodes that take the value check the quaternion's norm themselves (they refuse a non-unit one
    at start).

    Raises:
        LaunchArgumentError: the file is missing, is not such a mapping, or names other frames.
    """
    source = Path(path)
    try:
        data = yaml.safe_load(source.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise LaunchArgumentError(f"hand_to_camera_file {source}: cannot be read: {err}") from None
    if not isinstance(data, dict):
        raise LaunchArgumentError(f"hand_to_camera_file {source}: expected a mapping")
    expected = {"parent_frame": f"{arm_id}_hand", "child_frame": CAMERA_FRAME}
    for key, frame in expected.items():
        if data.get(key) != frame:
            raise LaunchArgumentError(f"hand_to_camera_file {source}: {key} must be {frame!r} "
                                      f"(arm_id {arm_id}), got {data.get(key)!r}")
    values = []
    for key, axes in (("translation", "xyz"), ("rotation", "xyzw")):
        block = data.get(key)
        if not isinstance(block, dict) or set(block) != set(axes):
            raise LaunchArgumentError(f"hand_to_camera_file {source}: {key} must be a mapping "
                                      f"with exactly the keys {', '.join(axes)}")
        for axis in axes:
            value = block[axis]
            if isinstance(value, bool) or not isinstance(value, int | float) \
                    or not math.isfinite(value):
                raise LaunchArgumentError(f"hand_to_camera_file {source}: {key}.{axis} must be "
                                          f"a finite number, got {value!r}")
            values.append(float(value))
    return tuple(values)


def parse_cell_args(arguments: dict[str, str]) -> CellArgs:
    """:class:`CellArgs` from the launch arguments ``arm_id``, ``use_sim_time``,
    ``hand_to_camera_file`` ('' = the parameter file's mount), ``table_z`` ('' = the file's)
    and ``gripper_action`` ('' = the file's), all strings as launch gives them."""
    arm_id = arguments["arm_id"]
    calibration = arguments.get("hand_to_camera_file", "").strip()
    return CellArgs(
        arm_id=arm_id,
        use_sim_time=parse_bool("use_sim_time", arguments["use_sim_time"]),
        hand_to_camera=load_hand_to_camera(calibration, arm_id) if calibration else None,
        table_z=parse_table_z(arguments.get("table_z", "")),
        gripper_action=arguments.get("gripper_action", "").strip() or None,
    )
