"""segmentation: /sqpd/scene_cloud -> /sqpd/segmented_cloud, one instance label per point.

Thin adapter: PointCloud2 (x y z FLOAT32 in ``<arm_id>_link0``, the table removed, as
cloud_preprocessor publishes it) -> (N, 3) points -> a :class:`sqpd_core.perception.segmentation.
Segmenter` -> PointCloud2 with the same header and points plus a ``label`` UINT32 field (PCL
``PointXYZL`` layout: x@0 y@4 z@8 label@16, point_step 32; 0 = no object, 1..K = objects,
numbered anew in every cloud). An empty scene cloud (width 0, no objects) gives an empty
segmented cloud, so the chain reports "no objects" instead of going silent.

``method``: ``geometric`` (locally convex connected patches, joined or split by superquadric
fit error, no training: :class:`sqpd_core.perception.segmentation.GeometricSegmenter`) or
``learned`` (the DGCNN of appendix C.1, :class:`sqpd_core.perception.dgcnn.LearnedSegmenter`,
with the weights of ``checkpoint``, '' = the shipped ones). Both rest objects on ``table_z``.
The geometric segmenter orients its normals towards the camera; the scene cloud does not carry
the camera pose, so its position is the ``viewpoint`` parameter (the segmenter only needs it
roughly: (0.3, 0, 1.2) gives the same mIoU in the simulated cell as the true position).

Latest wins: the scene cloud is read with depth 1, so a cloud that arrives while one is being
segmented replaces any older waiting one. A cloud the node cannot use is refused with a logged
reason (one line per kind of reason per ``refusal_log_period``), and nothing is published for
it; the node keeps running.
"""

from __future__ import annotations

import math
from functools import partial
from pathlib import Path

import numpy as np
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2

from sqpd_core import pointcloud2 as pc2
from sqpd_core.cell import CellGeometry
from sqpd_core.kinematics import ARM_IDS, arm_model
from sqpd_core.perception.dgcnn import load_segmenter
from sqpd_core.perception.segmentation import GeometricSegmenter, SegmentationConfig, Segmenter
from sqpd_ros.conversions import InputError, cloud_msg, decode_base_cloud
from sqpd_ros.refusal_log import RefusalLog
from sqpd_ros.runner import ParameterError, declare, run_node

#: The segmentation methods, both behind the Segmenter protocol.
METHODS = ("geometric", "learned")
#: The simulated cell's depth camera at its capture pose, base frame [m] (FK of sim_bridge's
#: capture joints times the nominal hand_to_camera, rounded to 1 cm).
CAPTURE_VIEWPOINT = (0.06, 0.0, 0.96)
#: In and out: reliable, as cloud_preprocessor publishes; depth 1, the newest cloud wins.
CLOUD_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
VIEWPOINT_CONSTRAINTS = "3 finite numbers x y z [m]"
#: Range of the table_z parameter [m] (as recognition's).
TABLE_Z_BOUNDS = (-1.0, 1.5)


class Segmentation(Node):
    """Labels the object points of each scene cloud by object."""

    def __init__(self) -> None:
        super().__init__("segmentation")
        param = partial(declare, self)
        arm_id = param("arm_id", "panda", "Franka arm: every scene cloud must be in frame "
                       "<arm_id>_link0", choices=ARM_IDS)
        method = param("method", "geometric", "segmentation method: geometric = locally convex "
                       "connected patches (no training), learned = the DGCNN (appendix C.1)",
                       choices=METHODS)
        checkpoint = param("checkpoint", "", "weights of the learned method; '' = the ones "
                           "shipped in sqpd_core/assets",
                           constraints="'' or an existing segmentation checkpoint; '' for "
                           "method geometric")
        table_z = param("table_z", CellGeometry.table_z, "table top height in the base frame "
                        "[m]; the learned method measures heights from it, the geometric one "
                        "fits superquadrics resting on it to join or split segments",
                        bounds=TABLE_Z_BOUNDS)
        threads = param("num_threads", 1, "torch threads of the learned method; 0 = every CPU "
                        "this process may use", bounds=(0, 256))
        viewpoint = param("viewpoint", list(CAPTURE_VIEWPOINT), "camera position in the base "
                          "frame x y z [m] the normals are oriented to (roughly is enough; "
                          "default: the simulated cell's capture pose)",
                          constraints=VIEWPOINT_CONSTRAINTS)
        self._max_points = param("max_points", 65536, "largest scene cloud accepted (height x "
                                 "width)", bounds=(1, 10_000_000))
        period = param("refusal_log_period", 5.0, "a refusal reason is logged at most once per "
                       "this period, per kind of reason [s]", bounds=(0.0, 3600.0))
        if len(viewpoint) != 3 or not all(map(math.isfinite, viewpoint)):
            raise ParameterError(self, "viewpoint", list(viewpoint), VIEWPOINT_CONSTRAINTS)
        self._frame = arm_model(arm_id).base_frame
        self._segmenter = _create_segmenter(self, method, checkpoint, table_z, threads,
                                            np.asarray(viewpoint, dtype=np.float64))
        self._refusals = RefusalLog(self.get_logger(), period)
        self._pub = self.create_publisher(PointCloud2, "/sqpd/segmented_cloud", CLOUD_QOS)
        self.create_subscription(PointCloud2, "/sqpd/scene_cloud", self._on_cloud, CLOUD_QOS)
        self.get_logger().info(f"publishing /sqpd/segmented_cloud ({method}) from "
                               f"/sqpd/scene_cloud in {self._frame}")

    def _on_cloud(self, msg: PointCloud2) -> None:
        try:
            points, _ = decode_base_cloud(msg, self._frame, self._max_points)
        except InputError as err:
            self._refusals.log(err.kind, f"refused /sqpd/scene_cloud: {err}")
            return
        labels = self._segmenter.segment(points)
        buf = pc2.xyz_to_buffer(points, extra_fields={"label": labels.astype(np.uint32)})
        self._pub.publish(cloud_msg(buf, msg.header))


def _create_segmenter(node: Node, method: str, checkpoint: str, table_z: float, threads: int,
                      viewpoint: np.ndarray) -> Segmenter:
    """The segmenter of ``method``.

    Raises:
        ParameterError: ``checkpoint`` set for the geometric method, not a file, or not a
            segmentation checkpoint.
    """
    if method == "geometric":
        if checkpoint:
            raise ParameterError(node, "checkpoint", checkpoint,
                                 "'' (method 'geometric' takes no checkpoint)")
        return GeometricSegmenter(SegmentationConfig(), viewpoint, table_z)
    if checkpoint and not Path(checkpoint).is_file():
        raise ParameterError(node, "checkpoint", checkpoint,
                             "'' (the shipped one) or an existing file")
    try:
        return load_segmenter(checkpoint or None, table_z=table_z, num_threads=threads)
    except Exception as err:  # torch.load raises many types on a file that is no checkpoint
        raise ParameterError(node, "checkpoint", checkpoint,
                             f"a segmentation checkpoint (loading it failed: {err!r})") from None


def main(args: list[str] | None = None) -> None:
    run_node(Segmentation, args)


if __name__ == "__main__":
    main()
