"""live_view: the running cell in a browser, 3D, on any machine (no RViz, no display needed).

It subscribes to what the cell publishes and logs it to a `rerun <https://rerun.io>`_ recording
that it serves itself: rerun's web viewer (HTML + Wasm, shipped inside the ``rerun-sdk`` wheel,
so nothing is fetched from the internet) on ``http://<host>:<web_port>`` and the recording's
gRPC stream on ``grpc_port``. Open the printed URL in a browser; a viewer that connects late
still gets what was logged before (up to ``memory_limit``, oldest data dropped first).

Why rerun: its viewer is bundled with the Python package, so a pip-wheel machine without ROS
tools or a desktop gets a live 3D view from one process. Foxglove's SDK serves the data too,
but its viewer is the Foxglove app, which a plain or offline machine does not have.

Shown, all in ``<arm_id>_link0`` on the stamps' time line ``ros_time``:

- ``world/scene_cloud``: ``/sqpd/scene_cloud``, the table-free 2048-point cloud (grey);
- ``world/segments``: ``/sqpd/segmented_cloud``, coloured by label (one colour per segment);
- ``world/objects``: ``/sqpd/objects``, the recognised superquadrics as meshes, one colour per
  object id (the colours of ``/sqpd/markers``);
- ``world/push`` and ``world/predicted``: each MPC step's chosen push (an arrow from its start
  point along its direction, its length) and the objects the model predicted after it (the
  same colours, translucent), from ``/sqpd/run_task``'s feedback;
- ``log``: one line per MPC step.
"""

from __future__ import annotations

from functools import partial
from urllib.parse import quote

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import PointCloud2

from sqpd_core.cell import CellGeometry
from sqpd_core.geometry import pose_from_pos_quat
from sqpd_core.kinematics import ARM_IDS, arm_model
from sqpd_core.superquadrics.mesh import superquadric_mesh
from sqpd_interfaces.action import RunTask
from sqpd_interfaces.msg import SuperquadricArray
from sqpd_ros.conversions import InputError, decode_base_cloud, superquadric_arrays
from sqpd_ros.recognition_node import object_colour
from sqpd_ros.refusal_log import RefusalLog
from sqpd_ros.runner import ParameterError, declare, run_node
from sqpd_ros.segmentation_node import CLOUD_QOS

#: Topic of /sqpd/run_task's feedback (rcl's hidden action topic, subscribable as a topic).
FEEDBACK_TOPIC = "/sqpd/run_task/_action/feedback"
#: Colours [RGBA 0-255]: the scene cloud, the push arrow, unlabelled segment points.
CLOUD_RGBA = (150, 150, 150, 255)
PUSH_RGBA = (230, 30, 30, 255)
UNLABELLED_RGBA = (90, 90, 90, 255)
#: Alpha of the predicted objects' meshes (0-255).
PREDICTED_ALPHA = 90
#: Point radius in the view [m].
POINT_RADIUS = 0.002


class LiveView(Node):
    """Serves a rerun web viewer and logs the cell's clouds, objects and pushes to it."""

    def __init__(self) -> None:
        super().__init__("live_view")
        param = partial(declare, self)
        arm_id = param("arm_id", "panda", "Franka arm: the clouds and objects are in frame "
                       "<arm_id>_link0", choices=ARM_IDS)
        web_port = param("web_port", 9090, "HTTP port of the web viewer (open "
                         "http://<host>:<web_port>)", bounds=(1, 65535))
        grpc_port = param("grpc_port", 9876, "gRPC port of the recording stream the viewer "
                          "connects to", bounds=(1, 65535))
        memory_limit = param("memory_limit", "512MiB", "most recording data kept for viewers "
                             "that connect later (rerun size, e.g. 512MiB); oldest dropped first",
                             constraints="a size with unit, e.g. 256MiB or 2GiB")
        self._mesh_resolution = param("mesh_resolution", 8, "superquadric mesh lattice "
                                      "segments per axis", bounds=(1, 64))
        self._max_points = param("max_points", 65536, "largest cloud accepted (height x width)",
                                 bounds=(1, 10_000_000))
        period = param("refusal_log_period", 5.0, "a refusal reason is logged at most once per "
                       "this period, per kind of reason [s]", bounds=(0.0, 3600.0))
        self._frame = arm_model(arm_id).base_frame
        self._refusals = RefusalLog(self.get_logger(), period)
        self._rec = rr.RecordingStream("sqpd_cell")
        self._rec.set_time("ros_time", timestamp=0.0)
        self._rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self._log_table()
        try:
            grpc = rr.serve_grpc(grpc_port=grpc_port, recording=self._rec,
                                 server_memory_limit=memory_limit,
                                 default_blueprint=_layout(CellGeometry()))
        except (RuntimeError, ValueError) as err:  # port taken, or a size rerun cannot read
            raise ParameterError(self, "grpc_port / memory_limit",
                                 f"{grpc_port} / {memory_limit}",
                                 f"a free port and a size such as 512MiB ({err})") from None
        try:
            rr.serve_web_viewer(web_port=web_port, open_browser=False, connect_to=grpc)
        except RuntimeError as err:
            raise ParameterError(self, "web_port", web_port, f"a free port ({err})") from None
        self.url = viewer_url(web_port, grpc_port)
        self.create_subscription(PointCloud2, "/sqpd/scene_cloud", self._on_scene, CLOUD_QOS)
        self.create_subscription(PointCloud2, "/sqpd/segmented_cloud", self._on_segments,
                                 CLOUD_QOS)
        self.create_subscription(SuperquadricArray, "/sqpd/objects", self._on_objects,
                                 QoSProfile(depth=5))
        self.create_subscription(RunTask.Impl.FeedbackMessage, FEEDBACK_TOPIC,
                                 self._on_feedback, QoSProfile(depth=10))
        self.get_logger().info(f"live view of the cell in {self._frame}: open {self.url}")

    def _log_table(self) -> None:
        """The table top as a flat box under the workspace (static)."""
        cell = CellGeometry()
        centre = [*cell.workspace_center, cell.table_z - 0.005]
        half = [*(np.asarray(cell.workspace_size) / 2), 0.005]
        self._rec.log("world/table", rr.Boxes3D(centers=[centre], half_sizes=[half],
                                                colors=[(200, 190, 170, 255)],
                                                fill_mode="solid"), static=True)

    def _stamp(self, header) -> None:
        self._rec.set_time("ros_time", timestamp=header.stamp.sec + 1e-9 * header.stamp.nanosec)

    def _decode(self, msg: PointCloud2, topic: str, label: bool):
        try:
            return decode_base_cloud(msg, self._frame, self._max_points, label=label)
        except InputError as err:
            self._refusals.log(err.kind, f"refused {topic}: {err}")
            return None

    def _on_scene(self, msg: PointCloud2) -> None:
        decoded = self._decode(msg, "/sqpd/scene_cloud", label=False)
        if decoded is not None:
            self._stamp(msg.header)
            self._rec.log("world/scene_cloud", rr.Points3D(decoded[0], colors=[CLOUD_RGBA],
                                                           radii=POINT_RADIUS))

    def _on_segments(self, msg: PointCloud2) -> None:
        decoded = self._decode(msg, "/sqpd/segmented_cloud", label=True)
        if decoded is None:
            return
        points, labels = decoded
        colours = np.array([UNLABELLED_RGBA if label == 0 else _rgba(int(label))
                            for label in labels], dtype=np.uint8).reshape(-1, 4)
        self._stamp(msg.header)
        self._rec.log("world/segments", rr.Points3D(points, colors=colours, radii=POINT_RADIUS))

    def _on_objects(self, msg: SuperquadricArray) -> None:
        if msg.header.frame_id != self._frame:
            self._refusals.log("frame", f"refused /sqpd/objects in frame "
                                        f"{msg.header.frame_id!r}, expected {self._frame!r}")
            return
        self._stamp(msg.header)
        self._rec.log("world/objects", self._meshes(msg.objects, alpha=255))

    def _on_feedback(self, msg) -> None:
        fb = msg.feedback
        push = fb.chosen_push
        distance = push.distance or CellGeometry.push_distance
        self._rec.set_time("ros_time", timestamp=self.get_clock().now().nanoseconds / 1e9)
        self._rec.log("world/push", rr.Arrows3D(
            origins=[[push.start.x, push.start.y, push.start.z]],
            vectors=[[distance * np.cos(push.yaw), distance * np.sin(push.yaw), 0.0]],
            colors=[PUSH_RGBA], radii=0.004))
        self._rec.log("world/predicted", self._meshes(fb.predicted_objects,
                                                      alpha=PREDICTED_ALPHA))
        self._rec.log("log", rr.TextLog(f"step {fb.step}: cost {fb.best_cost:.4f}, push from "
                                        f"({push.start.x:.3f}, {push.start.y:.3f}) m at "
                                        f"{np.degrees(push.yaw):.0f} deg, plan "
                                        f"{fb.plan_ms:.0f} ms"))

    def _meshes(self, objects, alpha: int) -> rr.Mesh3D | rr.Clear:
        """All ``objects`` as one mesh (vertex colours per object id), or a clear when none."""
        if len(objects) == 0:
            return rr.Clear(recursive=False)
        a = superquadric_arrays(objects)
        poses = pose_from_pos_quat(a["positions"], a["quaternions"])
        vertices, faces, colours = [], [], []
        offset = 0
        for i, obj in enumerate(objects):
            v, f = superquadric_mesh(a["sizes"][i], a["e1"][i], a["e2"][i],
                                     self._mesh_resolution, poses[i])
            vertices.append(v)
            faces.append(f + offset)
            colours.append(np.tile([*_rgba(int(obj.id))[:3], alpha], (len(v), 1)))
            offset += len(v)
        return rr.Mesh3D(vertex_positions=np.concatenate(vertices),
                         triangle_indices=np.concatenate(faces),
                         vertex_colors=np.concatenate(colours).astype(np.uint8))


def viewer_url(web_port: int, grpc_port: int, host: str = "127.0.0.1") -> str:
    """The page a browser opens: the web viewer, told where the recording stream is."""
    stream = f"rerun+http://{host}:{grpc_port}/proxy"
    return f"http://{host}:{web_port}/?url={quote(stream, safe='')}"


def _layout(cell: CellGeometry) -> rrb.Blueprint:
    """The viewer's default layout: the 3D view, looking at the workspace from the front and
    above the robot, over the step log; side panels collapsed."""
    cx, cy = cell.workspace_center
    eye = rrb.EyeControls3D(position=[cx + 0.55, cy - 0.45, cell.table_z + 0.5],
                            look_target=[cx, cy, cell.table_z], eye_up=[0.0, 0.0, 1.0])
    view = rrb.Spatial3DView(origin="world", name="cell (base frame)", eye_controls=eye)
    return rrb.Blueprint(rrb.Vertical(view, rrb.TextLogView(origin="log", name="MPC steps"),
                                      row_shares=[5, 1]), collapse_panels=True)


def _rgba(obj_id: int) -> tuple[int, int, int, int]:
    """The /sqpd/markers colour of an object id, as 0-255 RGBA (opaque)."""
    c = object_colour(obj_id)
    return round(255 * c.r), round(255 * c.g), round(255 * c.b), 255


def main(args: list[str] | None = None) -> None:
    run_node(LiveView, args)


if __name__ == "__main__":
    main()
