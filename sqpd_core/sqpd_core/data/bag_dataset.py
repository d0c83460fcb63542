"""Push tuples from a rosbag2 recording of the cell, labelled without ground truth.

``sqpd dataset from-bag BAG --out DIR``: the bag of ``sqpd record`` (or of ``ros2 bag record``
on the real cell, with the same topics) is cut into one tuple per successful executed push
(``/sqpd/executed_pushes``):

- before: the last ``/sqpd/objects`` stamped in the rest before the push (after the previous
  push ended, before this one started): the recognised shapes and poses;
- the push: start point, direction and length as executed;
- after: the first ``/points2`` cloud stamped ``settle_time`` or more after the push ended, in
  the base frame by forward kinematics of the ``/joint_states`` message nearest its stamp
  (pinocchio) and the wrist camera mount, preprocessed, segmented and recognised with the
  geometric perception path, and every before object's pose after the push estimated by
  registration (:func:`sqpd_core.data.labelling.label_push`: association, then ICP of the after
  segment to the before superquadric's surface).

A push becomes a tuple only when every before object got a label (a toppled, lost or merged
object drops the push; the reasons are counted). Nothing here reads a ``/sim`` topic: the
simulator's ground truth in a simulated recording is for :func:`label_error_report` only.

Arrays: poses (4, 4) float64 in the robot base frame [m]; clouds float32 [m].
"""

from __future__ import annotations

import json
import math
from bisect import bisect_left, bisect_right
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader
from scipy.optimize import linear_sum_assignment
from tqdm import tqdm

from sqpd_core import pointcloud2 as pc2
from sqpd_core.cell import DEFAULT_HAND_TO_CAMERA, CellGeometry
from sqpd_core.data.dataset import (
    PushTuple,
    load_tuple,
    save_tuple,
    tuple_filename,
    tuple_paths,
)
from sqpd_core.data.labelling import (
    LabelConfig,
    carried_reference,
    label_errors,
    label_push,
    summarise_label_errors,
)
from sqpd_core.data.objects import ShapeClass
from sqpd_core.dynamics.features import shape_class_from_exponents
from sqpd_core.geometry import pose_from_pos_quat
from sqpd_core.kinematics import arm_model
from sqpd_core.perception.fitting import FittedSuperquadric
from sqpd_core.perception.paths import capture_viewpoint, perception_path
from sqpd_core.perception.pipeline import PipelineConfig, preprocess_scene
from sqpd_core.provenance import write_json_atomic

#: Topics the labels are made from.
CLOUD_TOPIC = "/points2"
JOINTS_TOPIC = "/joint_states"
OBJECTS_TOPIC = "/sqpd/objects"
PUSHES_TOPIC = "/sqpd/executed_pushes"
#: Ground truth of a simulated recording (evaluation only).
TRUTH_POSES_TOPIC = "/sim/object_poses"
TRUTH_SCENE_TOPIC = "/sim/scene_objects"
#: The report ``sqpd dataset from-bag`` writes next to the tuples.
REPORT_FILE = "from_bag.json"


@dataclass(frozen=True)
class BagConfig:
    """How a recording is cut and labelled."""

    arm_id: str = "panda"  # joints <arm_id>_joint1..7 of /joint_states, base frame <arm_id>_link0
    #: wrist camera mount: (4, 4) pose [m] of depth_camera_link in the hand frame
    hand_to_camera: tuple[tuple[float, ...], ...] = DEFAULT_HAND_TO_CAMERA
    table_z: float = CellGeometry.table_z  # table top height, base frame [m]
    max_joint_state_age: float = 0.05  # largest |cloud - joint state| stamp difference [s]
    settle_time: float = 0.0  # the after cloud is stamped at least this long after the push [s]
    seed: int = 0  # seeds preprocessing, segmentation and the registration's model samples
    label: LabelConfig = field(default_factory=LabelConfig)

    def __post_init__(self) -> None:
        mount = np.asarray(self.hand_to_camera, dtype=np.float64)
        if mount.shape != (4, 4) or not np.isfinite(mount).all() \
                or not np.allclose(mount[3], (0.0, 0.0, 0.0, 1.0)):
            raise ValueError(f"hand_to_camera: expected a (4, 4) rigid pose, got "
                             f"{self.hand_to_camera}")
        for name in ("table_z", "max_joint_state_age", "settle_time"):
            value = getattr(self, name)
            if not math.isfinite(value) or (name != "table_z" and value < 0):
                raise ValueError(f"{name}: expected a finite value (>= 0 for times), got {value}")


@dataclass(frozen=True)
class ExecutedPush:
    """One ``/sqpd/executed_pushes`` message: stamps [ns], push in the base frame."""

    start_ns: int
    end_ns: int
    start: np.ndarray  # (3,) float64 push start of the tool tip [m]
    yaw: float  # push direction [rad]
    distance: float  # [m]
    success: bool


@dataclass(frozen=True)
class Recording:
    """The small streams of a bag, in stamp order (clouds stay in the bag until needed)."""

    pushes: list[ExecutedPush]
    objects: list[tuple[int, list[FittedSuperquadric]]]  # (stamp [ns], recognised objects)
    joints: list[tuple[int, np.ndarray]]  # (stamp [ns], (7,) arm joints [rad])
    cloud_stamps: list[int]  # [ns], every /points2 message


def _stamp(header: Any) -> int:
    return int(header.stamp.sec) * 10**9 + int(header.stamp.nanosec)


def _fits(msg: Any) -> list[FittedSuperquadric]:
    """Superquadric messages as upright recognised objects (class decided on e1, e2)."""
    out = []
    for obj in msg.objects:
        p, q = obj.pose.position, obj.pose.orientation
        pose = pose_from_pos_quat(np.array([p.x, p.y, p.z]), np.array([q.x, q.y, q.z, q.w]))
        shape = shape_class_from_exponents(obj.e1, obj.e2)
        out.append(FittedSuperquadric(pose=pose, sizes=np.asarray(obj.size, dtype=np.float64),
                                      e1=float(obj.e1), e2=float(obj.e2),
                                      shape_class=ShapeClass(int(shape)),
                                      fit_error=float(obj.fit_error)))
    return out


def read_recording(bag: Path, arm_id: str = "panda") -> Recording:
    """Executed pushes, recognised objects, arm joints and cloud stamps of ``bag``.

    Raises:
        ValueError: the bag lacks one of the topics the labels are made from.
    """
    names = arm_model(arm_id).joint_names
    pushes, objects, joints, clouds = [], [], [], []
    with AnyReader([Path(bag)]) as reader:
        missing = {CLOUD_TOPIC, JOINTS_TOPIC, OBJECTS_TOPIC, PUSHES_TOPIC} - set(reader.topics)
        if missing:
            raise ValueError(f"{bag}: no {sorted(missing)} recorded")
        wanted = [c for c in reader.connections if c.topic in
                  (CLOUD_TOPIC, JOINTS_TOPIC, OBJECTS_TOPIC, PUSHES_TOPIC)]
        for connection, _, raw in reader.messages(connections=wanted):
            if connection.topic == CLOUD_TOPIC:  # only the stamp: the header comes first
                clouds.append(_cloud_stamp(reader, connection, raw))
                continue
            msg = _message(reader, raw, connection)
            if connection.topic == JOINTS_TOPIC:
                position = dict(zip(msg.name, msg.position, strict=False))
                if all(n in position for n in names):
                    joints.append((_stamp(msg.header),
                                   np.array([position[n] for n in names], dtype=np.float64)))
            elif connection.topic == OBJECTS_TOPIC:
                objects.append((_stamp(msg.header), _fits(msg)))
            else:
                s = msg.push.start
                pushes.append(ExecutedPush(
                    int(msg.start.sec) * 10**9 + int(msg.start.nanosec), _stamp(msg.header),
                    np.array([s.x, s.y, s.z], dtype=np.float64), float(msg.push.yaw),
                    float(msg.push.distance), bool(msg.success)))
    for stream in (pushes, objects, joints):
        stream.sort(key=lambda item: item[0] if isinstance(item, tuple) else item.start_ns)
    return Recording(pushes, objects, joints, sorted(clouds))


def _message(reader: AnyReader, raw: bytes, connection: Any) -> Any:
    """One deserialized message (a rosbags dataclass of the bag's own type definition)."""
    return reader.deserialize(raw, connection.msgtype)


def _cloud_stamp(reader: AnyReader, connection: Any, raw: bytes) -> int:
    return _stamp(_message(reader, raw, connection).header)


def _clouds(bag: Path, stamps: set[int]) -> Iterator[tuple[int, Any]]:
    """The /points2 messages of ``bag`` whose stamps are in ``stamps``, in bag order."""
    with AnyReader([Path(bag)]) as reader:
        wanted = [c for c in reader.connections if c.topic == CLOUD_TOPIC]
        for connection, _, raw in reader.messages(connections=wanted):
            msg = _message(reader, raw, connection)
            if _stamp(msg.header) in stamps:
                yield _stamp(msg.header), msg


def _camera_points(msg: Any) -> np.ndarray:
    """(H, W, 3) float32 camera points [m] of a deserialized PointCloud2, NaN for no return."""
    fields = tuple(pc2.FieldSpec(f.name, f.offset, f.datatype, f.count) for f in msg.fields)
    buffer = pc2.CloudBuffer(height=msg.height, width=msg.width, fields=fields,
                             is_bigendian=msg.is_bigendian, point_step=msg.point_step,
                             row_step=msg.row_step, data=bytes(msg.data), is_dense=msg.is_dense)
    return pc2.buffer_to_xyz(buffer)


@dataclass(frozen=True)
class _Cut:
    """One push to label: its index, the push, the objects before, the after cloud's stamp."""

    index: int
    push: ExecutedPush
    before: list[FittedSuperquadric]
    before_ns: int
    after_ns: int


def cut_pushes(rec: Recording, settle_ns: int) -> tuple[list[_Cut], Counter[str]]:
    """The labellable pushes of a recording and why the others are not."""
    cuts: list[_Cut] = []
    skipped: Counter[str] = Counter()
    object_stamps = [s for s, _ in rec.objects]
    previous_end = -1
    for index, push in enumerate(rec.pushes):
        rest_start, previous_end = previous_end, push.end_ns
        if not push.success:
            skipped["push_failed"] += 1
            continue
        k = bisect_left(object_stamps, push.start_ns) - 1  # last objects before the start
        if k < 0 or object_stamps[k] <= rest_start or not rec.objects[k][1]:
            skipped["no_objects_before"] += 1
            continue
        j = bisect_left(rec.cloud_stamps, push.end_ns + settle_ns)
        if j == len(rec.cloud_stamps):
            skipped["no_cloud_after"] += 1
            continue
        next_start = rec.pushes[index + 1].start_ns if index + 1 < len(rec.pushes) else None
        if next_start is not None and rec.cloud_stamps[j] >= next_start:
            skipped["no_cloud_after"] += 1
            continue
        cuts.append(_Cut(index, push, rec.objects[k][1], object_stamps[k], rec.cloud_stamps[j]))
    return cuts, skipped


def _nearest_index(stamps: list[int], stamp: int) -> int | None:
    """Index of the stamp in sorted ``stamps`` [ns] nearest ``stamp`` [ns]; None if empty."""
    k = bisect_left(stamps, stamp)
    near = [i for i in (k - 1, k) if 0 <= i < len(stamps)]
    return min(near, key=lambda i: abs(stamps[i] - stamp)) if near else None


def _joints_at(rec: Recording, stamp: int, max_age_ns: int) -> np.ndarray | None:
    stamps = [s for s, _ in rec.joints]
    best = _nearest_index(stamps, stamp)
    if best is None or abs(stamps[best] - stamp) > max_age_ns:
        return None
    return rec.joints[best][1]


def bag_to_tuples(bag: Path, out: Path, config: BagConfig | None = None,
                  progress: bool = True) -> dict[str, Any]:
    """Write one :class:`PushTuple` per labelled push of ``bag`` into ``out``; the report
    (also ``out/from_bag.json``): counts, skip reasons and each tuple's registration fit.

    Raises:
        ValueError: ``out`` holds tuples already (a split of another run would be mixed in).
    """
    if any(tuple_paths(out)):
        raise ValueError(f"{out} holds push tuples already: choose a new directory (tuples "
                         "of another run would be mixed with these)")
    config = config or BagConfig()
    rec = read_recording(bag, config.arm_id)
    cuts, skipped = cut_pushes(rec, round(config.settle_time * 1e9))
    by_stamp = {c.after_ns: c for c in cuts}
    arm = arm_model(config.arm_id)
    mount = np.asarray(config.hand_to_camera, dtype=np.float64)
    path = perception_path("geometric", table_z=config.table_z, seed=config.seed)
    viewpoint = capture_viewpoint(config.arm_id)
    pipeline = PipelineConfig(geometry=CellGeometry(table_z=config.table_z))
    rng = np.random.default_rng(config.seed)
    written: list[dict[str, Any]] = []
    bar = tqdm(total=len(cuts), unit="push", desc=f"label {Path(bag).name}",
               disable=not progress)
    for after_ns, msg in _clouds(bag, set(by_stamp)):
        cut = by_stamp.pop(after_ns)
        bar.update()
        q = _joints_at(rec, after_ns, round(config.max_joint_state_age * 1e9))
        if q is None:
            skipped["no_joint_state"] += 1
            continue
        scene = preprocess_scene(_camera_points(msg), arm.hand_pose(q) @ mount, pipeline, rng)
        if not scene.has_objects:
            skipped["no_objects_after"] += 1
            continue
        labels = path.segment(scene.points, viewpoint)
        fits = path.recognize(scene.points, labels, config.table_z, rng)
        result = label_push(cut.before, scene.points, labels, fits, config.table_z,
                            config.label, rng)
        if not result.complete:
            for obj in result.objects:
                if obj.pose_after is None:
                    skipped[obj.reason.split(":")[0]] += 1
                    break
            continue
        save_tuple(Path(out), _tuple(cut, result.poses_after, config))
        written.append({"push": cut.index, "before_ns": cut.before_ns, "after_ns": after_ns,
                        "fitness": [round(o.fitness, 4) for o in result.objects],
                        "rmse_m": [round(o.rmse, 5) for o in result.objects]})
    bar.close()
    report = {"bag": str(bag), "out": str(out), "pushes": len(rec.pushes),
              "tuples": len(written), "skipped": dict(skipped), "config": {
                  "arm_id": config.arm_id, "hand_to_camera": mount.tolist(),
                  "table_z": config.table_z, "settle_time": config.settle_time,
                  "seed": config.seed}, "labelled": written}
    write_json_atomic(Path(out) / REPORT_FILE, report)
    return report


def _tuple(cut: _Cut, after: list, config: BagConfig) -> PushTuple:
    before = cut.before
    return _push_tuple(cut, "recognised", np.stack([o.sizes for o in before]),
                       np.array([o.e1 for o in before]), np.array([o.e2 for o in before]),
                       np.stack([o.pose for o in before]), np.stack(after), config)


def _push_tuple(cut: _Cut, kind: str, sizes: np.ndarray, e1: np.ndarray, e2: np.ndarray,
                before: np.ndarray, after: np.ndarray, config: BagConfig) -> PushTuple:
    """The tuple of ``cut``'s push: (M, 3) half-extents [m], (M,) exponents, (M, 4, 4) poses
    before and after, base frame [m]; objects named ``<kind>_<i>``."""
    return PushTuple(
        names=np.array([f"{kind}_{i}" for i in range(len(sizes))]),
        shape_class=shape_class_from_exponents(e1, e2), sizes=sizes, e1=e1, e2=e2,
        poses_before=before, poses_after=after, push_start=cut.push.start,
        push_yaw=np.array(cut.push.yaw), push_distance=np.array(cut.push.distance),
        table_z=np.array(config.table_z), cloud=np.zeros((0, 3), np.float32),
        cloud_labels=np.zeros(0, np.uint8), seed=np.array(config.seed, dtype=np.int64),
        sequence=np.array(cut.index, dtype=np.int64), step=np.array(0, dtype=np.int64))


@dataclass(frozen=True)
class _TruthPair:
    """The simulator's truth around one labelled push (scene order), matched to the tuple."""

    before: np.ndarray  # (M, 4, 4) float64 true poses before the push, base frame [m]
    after: np.ndarray  # (M, 4, 4) float64 true poses after it [m]
    sizes: np.ndarray  # (M, 3) float64 true half-extents [m]
    e1: np.ndarray  # (M,) float64 true exponents
    e2: np.ndarray  # (M,) float64
    rows: np.ndarray  # (K,) int indices of the tuple's recognised objects ...
    cols: np.ndarray  # (K,) int ... and of the true objects matched to them


def _truth_of_labelled(bag: Path, data: Path) -> Iterator[tuple[dict, PushTuple, _TruthPair]]:
    """For every tuple ``from-bag`` wrote to ``data``: its report entry, the tuple, and the
    simulator's truth around its push (from ``bag``), true objects matched to the recognised
    ones by their centres before the push (Hungarian; a recognised object left without a true
    one is left out of ``rows``)."""
    report = _read_report(data)
    truth = _truth_poses(bag)
    stamps = [s for s, _ in truth]
    scenes = _truth_scenes(bag)
    scene_stamps = [s for s, *_ in scenes]
    for item in report["labelled"]:
        sample = _load(data, item["push"])
        before = _nearest(truth, stamps, item["before_ns"])
        after = _nearest(truth, stamps, item["after_ns"])
        k = bisect_right(scene_stamps, item["before_ns"]) - 1
        if k < 0 or len(scenes[k][1]) != len(before):
            raise ValueError(f"{bag}: no {TRUTH_SCENE_TOPIC} message of the scene of push "
                             f"{item['push']}")
        d = np.linalg.norm(sample.poses_before[:, None, :2, 3] - before[None, :, :2, 3], axis=-1)
        rows, cols = linear_sum_assignment(d)
        yield item, sample, _TruthPair(before, after, *scenes[k][1:], rows, cols)


def label_error_report(bag: Path, data: Path) -> dict[str, Any]:
    """Errors of the labels in ``data`` (written by :func:`bag_to_tuples` from ``bag``) against
    the simulator's ground truth recorded in ``bag`` (``/sim/object_poses``): the reference of a
    label is the recognised before pose carried by the true motion
    (:func:`~sqpd_core.data.labelling.carried_reference`), true objects matched to recognised
    ones by their centres before the push (Hungarian; a recognised object left without a true
    one is counted, not scored). Beside it the errors of "no motion" labels (the before poses)
    on the same objects."""
    labelled, unmoved = [], []
    spurious = 0
    for _, sample, t in _truth_of_labelled(bag, data):
        rows, cols = t.rows, t.cols
        spurious += sample.num_objects - len(rows)
        reference = carried_reference(t.before[cols], t.after[cols], sample.poses_before[rows])
        args = (reference, sample.sizes[rows], sample.e1[rows], sample.e2[rows])
        labelled.append(label_errors(list(sample.poses_after[rows]), *args))
        unmoved.append(label_errors(list(sample.poses_before[rows]), *args))
    return {"tuples": len(labelled), "unmatched_recognised_objects": spurious,
            "registration": summarise_label_errors(labelled),
            "no_motion": summarise_label_errors(unmoved)}


#: What :func:`truth_tuples` replaces: the labels only, or the recognised inputs too.
TRUTH_VARIANTS = ("labels", "all")


def truth_tuples(bag: Path, data: Path, out: Path, replace_what: str) -> tuple[int, int]:
    """Diagnosis of a simulated recording: the tuples ``from-bag`` wrote to ``data``, rewritten
    to ``out`` with the simulator's truth from ``bag``, to tell the labels' share of a result
    from the rest (never a training set for the loop itself, which must not read ground truth).

    ``replace_what`` = ``labels``: the recognised objects before the push stay, each label is the
    recognised pose carried by the true motion (:func:`label_error_report`'s reference);
    ``all``: the true shapes and the true poses before and after (the tuple ``sqpd generate``
    would have written for the push). The from-bag report is copied along (less the tuples
    left out), so ``label-error`` runs on ``out``. Returns the numbers of tuples written and left
    out (those with a recognised object that no true object matches).
    """
    if replace_what not in TRUTH_VARIANTS:
        raise ValueError(f"replace_what: expected one of {TRUTH_VARIANTS}, got {replace_what!r}")
    if any(tuple_paths(out)):
        raise ValueError(f"{out} holds push tuples already: choose a new directory")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    kept, left_out = [], 0
    for item, sample, t in _truth_of_labelled(bag, data):
        if len(t.rows) != sample.num_objects:  # a spurious recognised object has no truth
            left_out += 1
            continue
        if replace_what == "labels":
            after = sample.poses_after.copy()
            after[t.rows] = carried_reference(t.before[t.cols], t.after[t.cols],
                                              sample.poses_before[t.rows])
            sample = replace(sample, poses_after=after)
        else:
            sample = replace(
                sample, names=np.array([f"true_{i}" for i in range(len(t.sizes))]),
                shape_class=shape_class_from_exponents(t.e1, t.e2), sizes=t.sizes, e1=t.e1,
                e2=t.e2, poses_before=t.before, poses_after=t.after)
        save_tuple(out, sample)
        kept.append(item)
    write_json_atomic(out / REPORT_FILE, _read_report(data) | {"labelled": kept})
    return len(kept), left_out


#: The report :func:`truth_pushes` writes next to its tuples.
TRUTH_REPORT_FILE = "truth_pushes.json"


def truth_pushes(bag: Path, out: Path, config: BagConfig | None = None) -> dict[str, Any]:
    """Held-out evaluation set from a simulated recording: one tuple per push that
    :func:`cut_pushes` cuts (successful, objects recognised before it, a cloud after it),
    labelled by ``from-bag`` or not, with the simulator's true shapes and poses before and after.
    A model is then scored on the pushes the running cell makes, not only on those the
    labelling keeps. Left out, as ``sqpd generate`` leaves them out: pushes that toppled an
    object (a true tilt or height change beyond :class:`LabelConfig`'s limits). The report (also
    ``out/truth_pushes.json``): counts and the reasons pushes were left out.

    Raises:
        ValueError: ``out`` holds tuples already, or ``bag`` has no ground truth.
    """
    if any(tuple_paths(out)):
        raise ValueError(f"{out} holds push tuples already: choose a new directory")
    config = config or BagConfig()
    rec = read_recording(bag, config.arm_id)
    cuts, skipped = cut_pushes(rec, round(config.settle_time * 1e9))
    truth = _truth_poses(bag)
    stamps = [s for s, _ in truth]
    scenes = _truth_scenes(bag)
    scene_stamps = [s for s, *_ in scenes]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for cut in cuts:
        before = _nearest(truth, stamps, cut.before_ns)
        after = _nearest(truth, stamps, cut.after_ns)
        k = bisect_right(scene_stamps, cut.before_ns) - 1
        if k < 0 or len(scenes[k][1]) != len(before) or len(after) != len(before):
            skipped["no_truth"] += 1
            continue
        _, sizes, e1, e2 = scenes[k]
        tilt = np.arccos(np.clip(np.einsum("mi,mi->m", before[:, :3, 2], after[:, :3, 2]),
                                 -1.0, 1.0))
        rise = np.abs(after[:, 2, 3] - before[:, 2, 3])
        if np.any(tilt > config.label.max_tilt) or np.any(rise > config.label.max_height_change):
            skipped["toppled"] += 1
            continue
        save_tuple(out, _push_tuple(cut, "true", sizes, e1, e2, before, after, config))
        written.append(cut.index)
    report = {"bag": str(bag), "out": str(out), "pushes": len(rec.pushes),
              "tuples": len(written), "skipped": dict(skipped), "written": written}
    write_json_atomic(out / TRUTH_REPORT_FILE, report)
    return report


def _read_report(data: Path) -> dict[str, Any]:
    path = Path(data) / REPORT_FILE
    if not path.is_file():
        raise ValueError(f"{data}: no {REPORT_FILE}; write it with `sqpd dataset from-bag`")
    return json.loads(path.read_text())


def _load(data: Path, index: int) -> PushTuple:
    return load_tuple(Path(data) / tuple_filename(index, 0))


def _truth_messages(bag: Path, topic: str) -> list[tuple[int, Any]]:
    """(header stamp [ns], deserialized message) of every ``topic`` message, in stamp order.

    Raises:
        ValueError: ``bag`` has no ``topic`` (only a simulated recording has ground truth).
    """
    out = []
    with AnyReader([Path(bag)]) as reader:
        if topic not in reader.topics:
            raise ValueError(f"{bag}: no {topic} (a simulated recording has it)")
        wanted = [c for c in reader.connections if c.topic == topic]
        for connection, _, raw in reader.messages(connections=wanted):
            msg = _message(reader, raw, connection)
            out.append((_stamp(msg.header), msg))
    out.sort(key=lambda item: item[0])
    return out


def _truth_poses(bag: Path) -> list[tuple[int, np.ndarray]]:
    """Every ``/sim/object_poses`` message in stamp order: (stamp [ns], (M, 4, 4) object poses
    in the robot base frame [m]), objects in scene order."""
    out = []
    for stamp, msg in _truth_messages(bag, TRUTH_POSES_TOPIC):
        p = np.array([(o.position.x, o.position.y, o.position.z) for o in msg.poses])
        q = np.array([(o.orientation.x, o.orientation.y, o.orientation.z, o.orientation.w)
                      for o in msg.poses])
        out.append((stamp, pose_from_pos_quat(p.reshape(-1, 3), q.reshape(-1, 4))))
    return out


def _truth_scenes(bag: Path) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
    """Every ``/sim/scene_objects`` message in stamp order: (stamp [ns], (M, 3) half-extents
    [m], (M,) e1, (M,) e2), objects in scene order (that of ``/sim/object_poses``)."""
    return [(stamp, np.array([o.size for o in msg.objects]).reshape(-1, 3),
             np.array([o.e1 for o in msg.objects]), np.array([o.e2 for o in msg.objects]))
            for stamp, msg in _truth_messages(bag, TRUTH_SCENE_TOPIC)]


def _nearest(truth: list[tuple[int, np.ndarray]], stamps: list[int], stamp: int) -> np.ndarray:
    best = _nearest_index(stamps, stamp)
    if best is None:
        raise ValueError("the recording has no ground-truth poses")
    return truth[best][1]
