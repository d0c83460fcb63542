"""cloud_preprocessor over real Fast DDS: the simulated cell's /points2 + /joint_states in, the
object points of the scene out; and every kind of bad input refused with a logged reason while
the node stays up and the next good cloud is processed.

Every wait is on an event (a message, a log line, a subscription matching) with a timeout.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState, PointCloud2, PointField
from std_msgs.msg import Header

from sim_bridge.cell.config import DEFAULT_CAPTURE_JOINTS
from sqpd_core import pointcloud2 as pc2
from sqpd_core.cell import DEFAULT_HAND_TO_CAMERA, CellGeometry
from sqpd_core.geometry import invert_pose, pose_from_pos_quat, transform_points
from sqpd_core.kinematics import arm_model
from sqpd_interfaces.srv import ResetScene
from sqpd_ros.conversions import cloud_buffer, cloud_msg

pytestmark = pytest.mark.ros

GEOMETRY = CellGeometry()
ARM = arm_model("panda")
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
CAMERA_FRAME = "depth_camera_link"


def _scene_clouds(ros) -> list[PointCloud2]:
    clouds: list[PointCloud2] = []
    ros.node.create_subscription(PointCloud2, "/sqpd/scene_cloud", clouds.append, RELIABLE)
    return clouds


def _xyz(msg: PointCloud2) -> np.ndarray:
    return pc2.buffer_to_xyz(cloud_buffer(msg), skip_nans=False).reshape(-1, 3)


def _inside_workspace(points: np.ndarray) -> np.ndarray:
    (x0, x1), (y0, y1), (z0, z1) = GEOMETRY.workspace_bounds
    return ((points[:, 0] >= x0) & (points[:, 0] <= x1) & (points[:, 1] >= y0)
            & (points[:, 1] <= y1) & (points[:, 2] >= z0) & (points[:, 2] <= z1))


def test_scene_cloud_of_the_simulated_cell(launch, ros) -> None:
    """2048 points, base frame, all in the workspace above the table, >= 95 % inside the boxes
    (grown by 5 mm) of the objects the simulator reports; the stamp is a /points2 stamp."""
    bridge = launch("sim_bridge")
    node = launch("cloud_preprocessor")
    scene = _scene_clouds(ros)
    stamps: set[tuple[int, int]] = set()
    ros.node.create_subscription(
        PointCloud2, "/points2", lambda m: stamps.add((m.header.stamp.sec, m.header.stamp.nanosec)),
        # Deep queue: two clouds arriving between spins must both be recorded.
        QoSProfile(depth=50, reliability=ReliabilityPolicy.BEST_EFFORT))
    reset = ros.node.create_client(ResetScene, "/sim/reset_scene")
    assert ros.spin_until(reset.service_is_ready, 60.0), bridge.log()
    response = ros.call(reset, ResetScene.Request(object_set="known", num_objects=3, seed=4),
                        timeout=60.0)
    assert response.success, response.message
    seen = len(scene)

    def stamp(m) -> tuple[int, int]:
        return (m.header.stamp.sec, m.header.stamp.nanosec)

    # The second cloud after the reset was rendered after it (one may have been in flight); its
    # stamp must be that of a /points2 cloud (this test's own reader may still be matching, so
    # wait for one whose input it has seen too).
    assert ros.spin_until(lambda: len(scene) >= seen + 2 and stamp(scene[-1]) in stamps,
                          60.0), node.log() + bridge.log()
    msg = scene[-1]
    assert msg.header.frame_id == "panda_link0"
    assert [(f.name, f.offset, f.datatype) for f in msg.fields] == [
        ("x", 0, pc2.FLOAT32), ("y", 4, pc2.FLOAT32), ("z", 8, pc2.FLOAT32)]
    points = _xyz(msg)
    assert points.shape == (2048, 3) and np.isfinite(points).all()
    assert _inside_workspace(points).all()
    on_object = np.zeros(len(points), dtype=bool)
    for obj in response.objects:
        p, q = obj.pose.position, obj.pose.orientation
        local = transform_points(invert_pose(pose_from_pos_quat([p.x, p.y, p.z],
                                                                [q.x, q.y, q.z, q.w])), points)
        on_object |= (np.abs(local) <= np.asarray(obj.size) + 0.005).all(axis=1)
    assert on_object.mean() >= 0.95, on_object.mean()
    print(f"on the objects: {on_object.mean():.4f}")
    assert node.alive(), node.log()


def _joint_state(stamp: Header, names: list[str]) -> JointState:
    q = dict(zip(ARM.joint_names, DEFAULT_CAPTURE_JOINTS, strict=True))
    return JointState(header=stamp, name=names, position=[q.get(n, 0.0) for n in names])


def _good_cloud(header: Header, shape: tuple[int, int] = (60, 80)) -> PointCloud2:
    """A table with one 8 x 8 x 5 cm box at the workspace centre, seen from the camera at the
    sim's capture joints (organized ``shape`` rows x columns, NaN first row), camera frame."""
    rng = np.random.default_rng(0)
    cx, cy = GEOMETRY.workspace_center
    rows, cols = shape
    x, y = np.meshgrid(np.linspace(cx - 0.25, cx + 0.25, cols),
                       np.linspace(cy - 0.25, cy + 0.25, rows))
    z = np.full_like(x, GEOMETRY.table_z)
    z[(np.abs(x - cx) <= 0.04) & (np.abs(y - cy) <= 0.04)] += 0.05
    base = np.stack([x, y, z], axis=-1) + rng.normal(0.0, 0.0005, size=(rows, cols, 3))
    camera = ARM.hand_pose(DEFAULT_CAPTURE_JOINTS) @ np.asarray(DEFAULT_HAND_TO_CAMERA)
    points = transform_points(invert_pose(camera), base).astype(np.float32)
    points[0] = np.nan
    return cloud_msg(pc2.xyz_to_buffer(points), header)


def _malformed(good: PointCloud2) -> list[tuple[str, PointCloud2, str]]:
    """(name, cloud, a piece of its logged reason) for every kind of bad cloud."""
    header = good.header
    h, w = good.height, good.width

    def cloud(fields, point_step, data, height=h, width=w, frame=CAMERA_FRAME) -> PointCloud2:
        msg = PointCloud2(header=Header(stamp=header.stamp, frame_id=frame), height=height,
                          width=width, point_step=point_step, row_step=width * point_step,
                          is_dense=False, is_bigendian=False)
        msg.fields = [PointField(name=n, offset=o, datatype=t, count=1) for n, o, t in fields]
        msg.data = bytes(data)
        return msg

    xyz = [("x", 0, pc2.FLOAT32), ("y", 4, pc2.FLOAT32), ("z", 8, pc2.FLOAT32)]
    data = bytes(good.data)
    as64 = _xyz(good).astype(np.float64).tobytes()
    nan = np.full((h * w, 4), np.nan, dtype=np.float32).tobytes()
    return [
        ("no-z", cloud(xyz[:2], 16, data), "cloud lacks field 'z'"),
        ("point-step", cloud(xyz, 8, data[: h * w * 8]), "beyond point_step 8"),
        ("offsets", cloud([*xyz[:2], ("z", 14, pc2.FLOAT32)], 16, data),
         "field 'z' ends at byte 18"),
        ("short-data", cloud(xyz, 16, data[:-16]), f"len(data) = {len(data) - 16}"),
        ("float64", cloud([("x", 0, pc2.FLOAT64), ("y", 8, pc2.FLOAT64), ("z", 16, pc2.FLOAT64)],
                          24, as64), "has datatype 8"),
        ("empty", cloud(xyz, 16, b"", height=0, width=0), "empty cloud"),
        ("all-nan", cloud(xyz, 16, nan), "has no finite point"),
        ("huge", cloud(xyz, 16, data, height=1, width=10**7), "10000000 points, more than"),
        ("frame", cloud(xyz, 16, data, frame="camera_base"), "cloud in frame 'camera_base'"),
    ]


def _matched_publishers(ros, node):
    """The /points2 and /joint_states publishers, once the node's readers have matched them."""
    clouds = ros.node.create_publisher(PointCloud2, "/points2", RELIABLE)
    states = ros.node.create_publisher(JointState, "/joint_states", RELIABLE)
    assert ros.spin_until(lambda: clouds.get_subscription_count() > 0
                          and states.get_subscription_count() > 0, 60.0), node.log()
    return clouds, states


def _publish_until(ros, publisher, msg, condition, timeout: float = 30.0) -> bool:
    """Publish ``msg`` once a second until ``condition()`` holds (True) or ``timeout`` passes.

    The node reads /points2 best effort: a cloud published before the node's reader has matched
    this writer is lost, so the first one may need a second send.
    """
    for _ in range(round(timeout)):
        publisher.publish(msg)
        if ros.spin_until(condition, 1.0):
            return True
    return False


def _send_until_logged(ros, publisher, msg, proc, text: str) -> None:
    assert _publish_until(ros, publisher, msg, lambda: text in proc.log()), (
        f"no {text!r} in:\n{proc.log()}")


def test_bad_input_is_refused_with_a_reason_and_the_next_good_cloud_is_processed(
        launch, ros) -> None:
    node = launch("cloud_preprocessor", "--ros-args", "-p", "refusal_log_period:=0.0")
    scene = _scene_clouds(ros)
    clouds, states = _matched_publishers(ros, node)
    header = Header(stamp=ros.node.get_clock().now().to_msg(), frame_id=CAMERA_FRAME)
    good = _good_cloud(header)

    # before any joint state
    _send_until_logged(ros, clouds, good, node, "no usable /joint_states message received")
    _send_until_logged(ros, states, _joint_state(header, list(ARM.joint_names[:6])), node,
                       "lacks joints ['panda_joint7']")
    states.publish(_joint_state(header, [*ARM.joint_names, "panda_finger_joint1"]))

    for name, msg, reason in _malformed(good):
        _send_until_logged(ros, clouds, msg, node, reason)
        assert node.alive(), f"{name}:\n{node.log()}"
    assert scene == [], "a scene cloud was published for a bad input"

    assert _publish_until(ros, clouds, good, lambda: scene), node.log()
    points = _xyz(scene[-1])
    assert points.shape == (2048, 3) and _inside_workspace(points).all()
    box = (np.abs(points[:, :2] - GEOMETRY.workspace_center) <= 0.045).all(axis=1)
    assert box.mean() > 0.95, box.mean()
    assert np.abs(points[box, 2] - GEOMETRY.table_z - 0.05).max() < 0.004
    assert "Traceback" not in node.log()


def test_refusals_are_logged_once_per_period(launch, ros) -> None:
    """Five joint states lacking a joint give one log line at the default 5 s period. The
    subscription is reliable and ordered: once the cloud posed by the good joint state published
    after them comes out, all five were handled."""
    node = launch("cloud_preprocessor")
    scene = _scene_clouds(ros)
    clouds, states = _matched_publishers(ros, node)
    header = Header(stamp=ros.node.get_clock().now().to_msg(), frame_id=CAMERA_FRAME)
    for _ in range(5):
        states.publish(_joint_state(header, list(ARM.joint_names[1:])))
    states.publish(_joint_state(header, list(ARM.joint_names)))
    assert _publish_until(ros, clouds, _good_cloud(header), lambda: scene), node.log()
    assert node.log().count("ignored /joint_states message") == 1, node.log()


#: Full-resolution clouds, one at a time: how many must arrive whole.
WHOLE_CLOUDS = 10
WHOLE_PERIOD_S = 0.5  # [s] between them: the node has processed the one before


def test_full_resolution_clouds_arrive_whole(launch, ros) -> None:
    """Best-effort 1.5 MB clouds are not lost in transport: the cell's Fast DDS profile
    (sqpd_bringup/config/fastdds.xml, set by env.sh) sizes shared memory and UDP buffers for
    them. With Fast DDS's built-in transports 1-3 of every 5 arrived here."""
    node = launch("cloud_preprocessor")
    scene = _scene_clouds(ros)
    clouds, states = _matched_publishers(ros, node)
    names = list(ARM.joint_names)

    def send() -> PointCloud2:
        header = Header(stamp=ros.node.get_clock().now().to_msg(), frame_id=CAMERA_FRAME)
        states.publish(_joint_state(header, names))
        return _good_cloud(header, FLOOD_SHAPE)

    assert _publish_until(ros, clouds, send(), lambda: scene), node.log()  # matched both ways
    scene.clear()
    for _ in range(WHOLE_CLOUDS):
        clouds.publish(send())
        ros.spin_until(lambda: False, WHOLE_PERIOD_S)
    ros.spin_until(lambda: len(scene) >= WHOLE_CLOUDS, 5.0)
    assert len(scene) >= WHOLE_CLOUDS - 1, (
        f"{len(scene)} of {WHOLE_CLOUDS} clouds arrived:\n{node.log()}")


#: The flood: full-resolution clouds (the Kinect's NFOV 2x2 binned 288 x 320, as the sim
#: renders) at the Kinect's top rate, for this long.
FLOOD_SHAPE = (288, 320)
FLOOD_RATE = 30.0  # [Hz]
FLOOD_S = 12.0  # [s]


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise AssertionError(f"no VmRSS for {pid}")


def test_a_points2_flood_is_handled_latest_wins_with_bounded_latency_and_memory(
        launch, ros) -> None:
    node = launch("cloud_preprocessor")
    scene: list[tuple[float, int]] = []  # (monotonic arrival [s], stamp [ns]) per scene cloud
    ros.node.create_subscription(
        PointCloud2, "/sqpd/scene_cloud",
        lambda m: scene.append((time.monotonic(),
                                m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)), RELIABLE)
    clouds, states = _matched_publishers(ros, node)
    template = _good_cloud(Header(frame_id=CAMERA_FRAME), FLOOD_SHAPE)
    names = list(ARM.joint_names)
    sent_at: dict[int, float] = {}  # stamp [ns] -> monotonic send time

    def send() -> None:
        stamp = ros.node.get_clock().now().to_msg()
        header = Header(stamp=stamp, frame_id=CAMERA_FRAME)
        states.publish(_joint_state(header, names))
        template.header = header
        clouds.publish(template)
        sent_at[stamp.sec * 10**9 + stamp.nanosec] = time.monotonic()

    send()  # warm up: the first cloud processed
    assert _publish_until(ros, clouds, template, lambda: scene), node.log()
    rss_before = _rss_mb(node.proc.pid)
    scene.clear()
    flood_start = time.monotonic()
    timer = ros.node.create_timer(1.0 / FLOOD_RATE, send)
    sent_before = len(sent_at)
    ros.spin_until(lambda: False, FLOOD_S)
    timer.cancel()
    sent = len(sent_at) - sent_before
    ros.spin_until(lambda: False, 3.0)  # the last processed clouds arrive
    rss_after = _rss_mb(node.proc.pid)

    scene = [(t, s) for t, s in scene if s in sent_at and sent_at[s] > flood_start]
    stamps = [s for _, s in scene]
    latency = np.array([t - sent_at[s] for t, s in scene])
    assert len(scene) >= 5, f"only {len(scene)} scene clouds during the flood:\n{node.log()}"
    assert len(scene) < sent, "every cloud processed: not a flood; raise FLOOD_RATE"
    assert stamps == sorted(stamps), "an older cloud processed after a newer one"
    third = len(latency) // 3
    early, late = np.median(latency[:third]), np.median(latency[-third:])
    print(f"flood: {sent} clouds of {FLOOD_SHAPE[0]}x{FLOOD_SHAPE[1]} in {FLOOD_S} s, "
          f"{len(scene)} processed; latency p50 {1000 * np.median(latency):.0f} ms, max "
          f"{1000 * latency.max():.0f} ms (first third {1000 * early:.0f} ms, last "
          f"{1000 * late:.0f} ms); RSS {rss_before:.0f} -> {rss_after:.0f} MB")
    # Latest wins: the backlog does not grow, so neither does the latency; memory is bounded.
    assert late < 2 * early + 0.5, (early, late)
    assert rss_after - rss_before < 100, (rss_before, rss_after)
    assert "Traceback" not in node.log()
