"""recognition: /sqpd/segmented_cloud -> one superquadric per object.

Thin adapter: PointCloud2 (x y z FLOAT32 + label UINT32 in ``<arm_id>_link0``, as the
segmentation node publishes it) -> upright superquadrics resting on the table at ``table_z`` ->
three messages with the input's header. ``method``: ``geometric`` =
:func:`sqpd_core.perception.fitting.fit_objects` (optimisation, no training), ``learned`` = the
recognition network of appendix C.1 (:class:`sqpd_core.perception.recognition_net.
LearnedRecognizer`, weights of ``checkpoint``, '' = the shipped ones); both give the same
:class:`~sqpd_core.perception.fitting.FittedSuperquadric` list:

- ``/sqpd/objects`` (sqpd_interfaces/SuperquadricArray): pose, size, exponents, ``fit_error``
  [m]. ``id`` = the object's index in increasing label order, which is label - 1 for both
  segmenters (labels 1..K; the geometric one keeps segments of at least 15 points, the learned
  one of at least 4; both recognition methods skip only segments under 4). Ids are *not*
  stable from one cloud to the next: the segmenter numbers its objects anew in every cloud.
- ``/sqpd/object_poses`` (geometry_msgs/PoseArray): the same poses in the same order.
- ``/sqpd/markers`` (visualization_msgs/MarkerArray) for RViz / Foxglove: a DELETEALL marker,
  then one TRIANGLE_LIST marker per object (namespace ``objects``, marker id = object id,
  body-frame mesh placed at the object's pose, one colour per id).

A cloud without objects (width 0, or every label 0) gives an empty SuperquadricArray and
PoseArray and a MarkerArray holding only the DELETEALL: "no objects" is said, not left out.

Latest wins (depth 1). A cloud the node cannot use is refused with a logged reason (one line
per kind of reason per ``refusal_log_period``) and nothing is published for it; the node keeps
running.
"""

from __future__ import annotations

import colorsys
from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np
from geometry_msgs.msg import Point, Pose, PoseArray
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from sqpd_core.cell import CellGeometry
from sqpd_core.geometry import pose_to_pos_quat
from sqpd_core.kinematics import ARM_IDS, arm_model
from sqpd_core.perception.fitting import FitConfig, FittedSuperquadric, fit_objects
from sqpd_core.perception.recognition_net import load_recognizer
from sqpd_core.superquadrics.mesh import superquadric_mesh
from sqpd_interfaces.msg import SuperquadricArray
from sqpd_ros.conversions import InputError, decode_base_cloud, superquadric_msg
from sqpd_ros.refusal_log import RefusalLog
from sqpd_ros.runner import ParameterError, declare, run_node

#: Input: reliable, as the segmentation node publishes; depth 1, the newest cloud wins.
CLOUD_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
#: Outputs: reliable, the last few kept for late readers.
OUT_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
#: Range of the table_z parameter [m] (as dynamics_server's).
TABLE_Z_BOUNDS = (-1.0, 1.5)
#: Marker namespace of the object meshes.
MARKER_NS = "objects"
#: Opacity of the object meshes [-].
MARKER_ALPHA = 0.8
#: The recognition methods; both give a list of FittedSuperquadric.
METHODS = ("geometric", "learned")
#: (points (M, 3) float64 [m] base frame, labels (M,)) -> one fit per segment, label order.
RecognizeFunction = Callable[[np.ndarray, np.ndarray], list[FittedSuperquadric]]


class Recognition(Node):
    """Fits one superquadric to each labelled segment of each segmented cloud."""

    def __init__(self) -> None:
        super().__init__("recognition")
        param = partial(declare, self)
        arm_id = param("arm_id", "panda", "Franka arm: every segmented cloud must be in frame "
                       "<arm_id>_link0", choices=ARM_IDS)
        self._table_z = param("table_z", CellGeometry.table_z, "table top height in the base "
                              "frame, where every object rests [m]; measure it on the real cell",
                              bounds=TABLE_Z_BOUNDS)
        method = param("method", "geometric", "recognition method: geometric = superquadric "
                       "fit by optimisation (no training), learned = the recognition network "
                       "(appendix C.1)", choices=METHODS)
        checkpoint = param("checkpoint", "", "weights of the learned method; '' = the ones "
                           "shipped in sqpd_core/assets",
                           constraints="'' or an existing recognition checkpoint; '' for "
                           "method geometric")
        threads = param("num_threads", 1, "torch threads of the learned method; 0 = every CPU "
                        "this process may use", bounds=(0, 256))
        seed = param("seed", 0, "seed of the point subsampling (of the fit, or of the "
                     "network's input)", bounds=(0, 2**31 - 1))
        self._max_points = param("max_points", 65536, "largest segmented cloud accepted "
                                 "(height x width)", bounds=(1, 10_000_000))
        self._resolution = param("mesh_resolution", 8, "lattice segments per axis of each "
                                 "marker mesh (12 n^2 triangles)", bounds=(1, 64))
        period = param("refusal_log_period", 5.0, "a refusal reason is logged at most once per "
                       "this period, per kind of reason [s]", bounds=(0.0, 3600.0))
        self._frame = arm_model(arm_id).base_frame
        self._recognize = _create_recognizer(self, method, checkpoint, threads, seed,
                                             self._table_z)
        self._refusals = RefusalLog(self.get_logger(), period)
        self._objects = self.create_publisher(SuperquadricArray, "/sqpd/objects", OUT_QOS)
        self._poses = self.create_publisher(PoseArray, "/sqpd/object_poses", OUT_QOS)
        self._markers = self.create_publisher(MarkerArray, "/sqpd/markers", OUT_QOS)
        self.create_subscription(PointCloud2, "/sqpd/segmented_cloud", self._on_cloud,
                                 CLOUD_QOS)
        self.get_logger().info(f"publishing /sqpd/objects, /sqpd/object_poses, /sqpd/markers "
                               f"({method}) from /sqpd/segmented_cloud in {self._frame}")

    def _on_cloud(self, msg: PointCloud2) -> None:
        try:
            points, labels = decode_base_cloud(msg, self._frame, self._max_points, label=True)
        except InputError as err:
            self._refusals.log(err.kind, f"refused /sqpd/segmented_cloud: {err}")
            return
        fits = self._recognize(points.astype(np.float64), labels)
        objects = SuperquadricArray(header=msg.header)
        poses = PoseArray(header=msg.header)
        markers = MarkerArray(markers=[Marker(header=msg.header, action=Marker.DELETEALL)])
        for obj_id, fit in enumerate(fits):
            position, quaternion = pose_to_pos_quat(fit.pose)
            sq = superquadric_msg(obj_id, position, quaternion, fit.sizes, fit.e1, fit.e2,
                                  fit.fit_error)
            objects.objects.append(sq)
            poses.poses.append(sq.pose)
            markers.markers.append(self._marker(msg.header, obj_id, fit, sq.pose))
        self._objects.publish(objects)
        self._poses.publish(poses)
        self._markers.publish(markers)

    def _marker(self, header: Header, obj_id: int, fit: FittedSuperquadric,
                pose: Pose) -> Marker:
        """The TRIANGLE_LIST mesh of one fit: body-frame vertices [m] placed at ``pose``."""
        vertices, faces = superquadric_mesh(fit.sizes, fit.e1, fit.e2, self._resolution)
        marker = Marker(header=header, ns=MARKER_NS, id=obj_id, type=Marker.TRIANGLE_LIST,
                        action=Marker.ADD, pose=pose, color=object_colour(obj_id),
                        frame_locked=False)
        marker.scale.x = marker.scale.y = marker.scale.z = 1.0
        marker.points = [Point(x=x, y=y, z=z) for x, y, z in vertices[faces.reshape(-1)].tolist()]
        return marker


def _create_recognizer(node: Node, method: str, checkpoint: str, threads: int, seed: int,
                       table_z: float) -> RecognizeFunction:
    """The recognition function of ``method``.

    Raises:
        ParameterError: ``checkpoint`` set for the geometric method, not a file, or not a
            recognition checkpoint.
    """
    if method == "geometric":
        if checkpoint:
            raise ParameterError(node, "checkpoint", checkpoint,
                                 "'' (method 'geometric' takes no checkpoint)")
        config, rng = FitConfig(), np.random.default_rng(seed)
        return lambda points, labels: fit_objects(points, labels, table_z, config, rng)
    if checkpoint and not Path(checkpoint).is_file():
        raise ParameterError(node, "checkpoint", checkpoint,
                             "'' (the shipped one) or an existing file")
    try:
        recognizer = load_recognizer(checkpoint or None, num_threads=threads, seed=seed)
    except Exception as err:  # torch.load raises many types on a file that is no checkpoint
        raise ParameterError(node, "checkpoint", checkpoint,
                             f"a recognition checkpoint (loading it failed: {err!r})") from None
    return lambda points, labels: recognizer.recognise(points, labels, table_z)


def object_colour(obj_id: int) -> ColorRGBA:
    """A colour per object id: hues a golden-ratio step apart, so neighbouring ids differ."""
    r, g, b = colorsys.hsv_to_rgb((obj_id * 0.618034) % 1.0, 0.75, 0.95)
    return ColorRGBA(r=r, g=g, b=b, a=MARKER_ALPHA)


def main(args: list[str] | None = None) -> None:
    run_node(Recognition, args)


if __name__ == "__main__":
    main()
