"""Record the cell's topics to a rosbag2 bag in Jazzy's default storage, MCAP.

A :class:`BagRecorder` lives on a node: one raw (serialized CDR) subscription per recorded topic,
each message written as it arrives with the node clock's time as its log time (simulation time
under ``use_sim_time``, as ``ros2 bag record --use-sim-time``), through ``rosbags`` (a
maintained pure-Python rosbag2 writer). The message definitions go into the MCAP file (schema
encoding ``ros2msg``), ours from the installed ``sqpd_interfaces`` .msg files, so ``ros2 bag
info``, Foxglove and ``rosbags``' reader open the bag without our packages.

Nothing half-written: the bag is written into ``<out>.part/<name>`` (so its files carry the
bag's name) and moved to ``out`` when it is closed; a killed recording leaves only the ``.part``
directory (removed when the same ``out`` is recorded again).
"""

from __future__ import annotations

import shutil
from collections import Counter
from dataclasses import dataclass
from functools import partial
from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from geometry_msgs.msg import PoseArray
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore
from sensor_msgs.msg import CameraInfo, JointState, PointCloud2

from sqpd_interfaces.msg import ExecutedPush, SuperquadricArray

#: rosbag2's bag format version of Jazzy.
BAG_VERSION = 9
#: Every subscription: reliable, deep enough that nothing is dropped while the writer works.
RECORD_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
#: Written by the recording driver from /sim/reset_scene's answer (evaluation only).
SCENE_TRUTH_TOPIC = "/sim/scene_objects"


@dataclass(frozen=True)
class RecordedTopic:
    """A topic the recorder subscribes to, with its message class."""

    name: str
    msg_type: type


#: What a push-learning recording holds: the sensor and arm streams the labels are made from,
#: the recognised objects, the executed pushes, and the simulator's ground truth (evaluation
#: only: nothing that makes labels reads a /sim topic).
CELL_TOPICS = (
    RecordedTopic("/points2", PointCloud2),
    RecordedTopic("/depth/camera_info", CameraInfo),
    RecordedTopic("/joint_states", JointState),
    RecordedTopic("/sqpd/objects", SuperquadricArray),
    RecordedTopic("/sqpd/executed_pushes", ExecutedPush),
    RecordedTopic("/sim/object_poses", PoseArray),
)


def type_name(msg_type: type) -> str:
    """``pkg/msg/Name`` of a generated rclpy message class."""
    return f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"


def recording_typestore() -> Typestore:
    """Jazzy's standard message types plus ``sqpd_interfaces``' (from its installed .msg)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    share = Path(get_package_share_directory("sqpd_interfaces")) / "msg"
    types = {}
    for path in sorted(share.glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"sqpd_interfaces/msg/{path.stem}"))
    store.register(types)
    return store


class BagRecorder:
    """Writes every message of ``topics`` (and what :meth:`write` is given) into ``out``.

    Args:
        node: the node whose subscriptions and clock are used.
        out: the bag directory to create; refused if it exists.
        topics: what to record.
        extra: topics written through :meth:`write` only, with their message class.

    Raises:
        FileExistsError: ``out`` exists already.
    """

    def __init__(self, node: Node, out: Path, topics: tuple[RecordedTopic, ...] = CELL_TOPICS,
                 extra: tuple[RecordedTopic, ...] = (
                     RecordedTopic(SCENE_TRUTH_TOPIC, SuperquadricArray),)) -> None:
        self.out = Path(out)
        if self.out.exists():
            raise FileExistsError(f"{self.out} exists: record into a new directory")
        self._partial = self.out.with_name(self.out.name + ".part")
        shutil.rmtree(self._partial, ignore_errors=True)  # what a killed recording left
        self._partial.mkdir(parents=True)
        self._node = node
        self.counts: Counter[str] = Counter()
        self._writer = Writer(self._partial / self.out.name, version=BAG_VERSION,
                              storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        store = recording_typestore()
        self._connections = {}
        for topic in (*topics, *extra):
            self._connections[topic.name] = self._writer.add_connection(
                topic.name, type_name(topic.msg_type), typestore=store)
        for topic in topics:
            node.create_subscription(topic.msg_type, topic.name,
                                     partial(self._on_message, topic.name), RECORD_QOS,
                                     raw=True)

    def _on_message(self, topic: str, data: bytes) -> None:
        self._writer.write(self._connections[topic], self._node.get_clock().now().nanoseconds,
                           data)
        self.counts[topic] += 1

    def write(self, topic: str, msg) -> None:
        """Write ``msg`` on ``topic`` (one of ``extra``) at the node clock's time."""
        self._on_message(topic, serialize_message(msg))

    def close(self) -> Path:
        """Finish the bag (MCAP summary, metadata.yaml) and move it to ``out``."""
        self._writer.close()
        (self._partial / self.out.name).rename(self.out)
        self._partial.rmdir()
        return self.out

    def abort(self) -> None:
        """Stop writing; the ``.part`` directory stays, ``out`` is never created."""
        self._writer.close()
