"""The simulated cell: PyBullet physics of the tables, the Panda and the objects, plus the
rendered wrist depth camera.

Every :class:`SimWorld` owns a private ``BulletClient`` in DIRECT mode: there is no
module-global PyBullet state, and any number of worlds coexist in one process. The world is
stepped explicitly (:meth:`SimWorld.step`), never by a free-running thread, so a seed and a
sequence of calls determine every result bit for bit.

Frames and units: SI (m, rad, s, kg). The world frame is the robot base frame (z up); every
pose is a (4, 4) float64 rigid transform in it. The camera frame is ``depth_camera_link``
(optical: x right, y down, z forward); see :mod:`sim_bridge.cell.camera`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim_bridge.cell.camera import (
    CameraFrame,
    add_depth_noise,
    add_point_noise,
    backproject_depth,
    depth_from_zbuffer,
    opengl_projection_matrix,
    opengl_view_matrix,
)
from sim_bridge.cell.config import CameraConfig, CellConfig
from sim_bridge.cell.robot import PandaRobot
from sim_bridge.quiet import BulletClient, connect_direct, pybullet, pybullet_data
from sqpd_core.data.objects import ObjectSpec, ShapeClass, object_library
from sqpd_core.geometry.transforms import make_pose, matrix_to_quat, pose_from_pos_quat, rot_z

__all__ = ["SimWorld"]

FloatArray = NDArray[np.float64]

#: Object colours (RGBA), cycled by the object's index in the scene (Tableau 10).
_PALETTE = (
    (0.122, 0.467, 0.706, 1.0), (1.000, 0.498, 0.055, 1.0), (0.173, 0.627, 0.173, 1.0),
    (0.839, 0.153, 0.157, 1.0), (0.580, 0.404, 0.741, 1.0), (0.549, 0.337, 0.294, 1.0),
    (0.890, 0.467, 0.761, 1.0), (0.498, 0.498, 0.498, 1.0), (0.737, 0.741, 0.133, 1.0),
    (0.090, 0.745, 0.812, 1.0),
)
_TABLE_RGBA = (0.80, 0.72, 0.60, 1.0)
_MOUNT_RGBA = (0.35, 0.35, 0.38, 1.0)
#: Where objects are parked (below the ground plane, out of the camera's view) while the
#: unoccluded area of another object is rendered [m].
_PARK_POSITION = (0.0, 0.0, -50.0)
#: Cyclic permutations of the box axes: entry k lists, for world x, y, z, the body axis laid
#: along it (k = 0 keeps body z up, k = 1 puts body x up, k = 2 body y).
_CYCLIC = ((0, 1, 2), (1, 2, 0), (2, 0, 1))
#: Where ER_TINY_RENDERER samples pixel (u, v), relative to the pixel centre [px]: it rasterises
#: at integer viewport coordinates, i.e. pixel corners, which is (u - 0.5, v + 0.5) in the
#: optical pixel convention (measured on silhouette edges and on the depth of tilted planes;
#: without the compensation a plane seen at 23 deg shows a 0.6 mm depth bias).
_TINY_RENDERER_SAMPLE_OFFSET = (-0.5, 0.5)
#: Draws of a single object position before a placement attempt is abandoned.
_PLACEMENT_DRAWS = 100
#: Object-object contacts whose normal is steeper than this support one object on another.
_SUPPORT_NORMAL_Z = math.cos(math.radians(45.0))


class SimWorld:
    """The cell: ground, robot mount table, workspace table, Panda, objects and wrist camera.

    The robot is created at ``config.robot.home_joints``; :meth:`random_drop` moves it to
    ``config.capture_joints``.

    Args:
        config: the cell layout, physics and scene-generation parameters.
        camera: the depth camera (intrinsics, range, noise, hand mount).
    """

    def __init__(self, config: CellConfig, camera: CameraConfig) -> None:
        self._config = config
        self._camera = camera
        self._client = connect_direct()
        c = self._client
        c.setAdditionalSearchPath(pybullet_data.getDataPath())
        c.setGravity(0.0, 0.0, config.gravity)
        c.setPhysicsEngineParameter(
            fixedTimeStep=config.time_step,
            numSolverIterations=config.solver_iterations,
            deterministicOverlappingPairs=1,
        )
        c.loadURDF("plane.urdf", basePosition=(0.0, 0.0, config.ground_z))
        self._create_box(
            np.asarray(config.mount_table_size) / 2.0, config.mount_table_center, _MOUNT_RGBA
        )
        self._table_id = self._create_box(
            np.asarray(config.table_size) / 2.0, config.table_center, _TABLE_RGBA
        )
        c.changeDynamics(self._table_id, -1, lateralFriction=config.table_lateral_friction)
        self._robot = PandaRobot(c, config.robot)
        self._object_ids: list[int] = []
        self._object_specs: list[ObjectSpec] = []
        #: Per object, (3,) float64 centre of mass in the body frame [m].
        self._object_coms: list[FloatArray] = []
        self._steps = 0
        self._saved: dict[int, tuple[int, tuple[int, ...]]] = {}
        self._K = camera.intrinsics
        self._projection = opengl_projection_matrix(
            camera.intrinsics, camera.width, camera.height, camera.near_clip, camera.far_clip,
            sample_offset=_TINY_RENDERER_SAMPLE_OFFSET,
        )

    # ------------------------------------------------------------------ access
    @property
    def client(self) -> BulletClient:
        """The world's private PyBullet client."""
        return self._client

    @property
    def config(self) -> CellConfig:
        """The cell parameters."""
        return self._config

    @property
    def camera(self) -> CameraConfig:
        """The camera parameters."""
        return self._camera

    @property
    def robot(self) -> PandaRobot:
        """The simulated Panda."""
        return self._robot

    @property
    def table_id(self) -> int:
        """PyBullet body id of the workspace table."""
        return self._table_id

    @property
    def sim_time(self) -> float:
        """Simulated time since the world was created [s] (steps x time step)."""
        return self._steps * self._config.time_step

    @property
    def object_ids(self) -> list[int]:
        """PyBullet body ids of the objects, in scene order (object i has label i + 1)."""
        return list(self._object_ids)

    @property
    def object_specs(self) -> list[ObjectSpec]:
        """Library specs of the objects, in scene order; extents are along the body axes."""
        return list(self._object_specs)

    def close(self) -> None:
        """Disconnect the PyBullet client (the world is unusable afterwards)."""
        if self._client.isConnected():
            self._client.disconnect()

    def __enter__(self) -> SimWorld:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # ----------------------------------------------------------------- physics
    def step(self, n: int = 1) -> None:
        """Advance the physics by ``n`` steps of ``config.time_step``.

        Before every step the robot's controller sends its motor targets for the step that
        starts at the current :attr:`sim_time`.
        """
        if n < 0:
            raise ValueError(f"n must be >= 0, got {n}")
        for _ in range(n):
            self._robot.apply_control(self.sim_time)
            self._client.stepSimulation()
            self._steps += 1

    def save_state(self) -> int:
        """Snapshot the physics state (poses and velocities of every body) and sim time.

        Returns:
            The state id for :meth:`restore_state` / :meth:`remove_state`.
        """
        state_id = int(self._client.saveState())
        self._saved[state_id] = (self._steps, tuple(self._object_ids))
        return state_id

    def restore_state(self, state_id: int) -> None:
        """Return to a snapshot; the robot then holds its restored joint positions.

        Raises:
            KeyError: unknown (or removed) state id.
            RuntimeError: the objects were spawned or cleared since the snapshot.
        """
        steps, ids = self._saved[state_id]
        if ids != tuple(self._object_ids):
            raise RuntimeError(
                f"state {state_id} was saved with objects {list(ids)}, the world now has "
                f"{self._object_ids}; a state can only be restored into the same scene"
            )
        self._client.restoreState(stateId=state_id)
        self._steps = steps
        self._robot.reset_controller()

    def remove_state(self, state_id: int) -> None:
        """Free a snapshot. Raises KeyError for an unknown id."""
        del self._saved[state_id]
        self._client.removeState(state_id)

    # ----------------------------------------------------------------- objects
    def spawn_objects(self, specs: Sequence[ObjectSpec], poses: ArrayLike) -> None:
        """Add objects at rest (to the objects already present).

        Boxes are ``GEOM_BOX`` with the spec's half extents, cylinders ``GEOM_CYLINDER``
        (radius, height) along body z; mass from the spec times ``object_mass_scale``, centre
        of mass at ``object_com_offset`` x the half extents in the body frame, friction from
        the cell config, colour from the object's index in the scene.

        Args:
            specs: N object specs.
            poses: (N, 4, 4) float64 body poses in the base frame [m].
        """
        T = np.asarray(poses, dtype=np.float64)
        if T.shape != (len(specs), 4, 4):
            raise ValueError(f"poses must be ({len(specs)}, 4, 4), got {T.shape}")
        quats = matrix_to_quat(T[:, :3, :3])
        c, cfg = self._client, self._config
        for spec, pose, quat in zip(specs, T, quats, strict=True):
            rgba = _PALETTE[len(self._object_ids) % len(_PALETTE)]
            if spec.shape is ShapeClass.BOX:
                half = [float(h) for h in spec.half_extents]
                collision = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
                visual = c.createVisualShape(pybullet.GEOM_BOX, halfExtents=half,
                                             rgbaColor=rgba)
            else:
                radius, height = spec.extents[0] / 2.0, spec.extents[2]
                collision = c.createCollisionShape(pybullet.GEOM_CYLINDER, radius=radius,
                                                   height=height)
                visual = c.createVisualShape(pybullet.GEOM_CYLINDER, radius=radius,
                                             length=height, rgbaColor=rgba)
            com = np.asarray(cfg.object_com_offset) * spec.half_extents
            body = c.createMultiBody(
                baseMass=spec.mass * cfg.object_mass_scale,
                baseCollisionShapeIndex=collision,
                baseVisualShapeIndex=visual,
                basePosition=pose[:3, 3].tolist(),
                baseOrientation=quat.tolist(),
                baseInertialFramePosition=com.tolist(),
            )
            c.changeDynamics(
                body, -1,
                lateralFriction=cfg.object_lateral_friction,
                spinningFriction=cfg.object_spinning_friction,
                activationState=pybullet.ACTIVATION_STATE_DISABLE_SLEEPING,
            )
            self._object_ids.append(body)
            self._object_specs.append(spec)
            self._object_coms.append(com)

    def clear_objects(self) -> None:
        """Remove every object (snapshots taken with objects become unrestorable)."""
        for body in self._object_ids:
            self._client.removeBody(body)
        self._object_ids.clear()
        self._object_specs.clear()
        self._object_coms.clear()

    def object_poses(self) -> FloatArray:
        """(N, 4, 4) float64 object body poses in the base frame [m], in scene order.

        The body frame is the geometric one (centred on the shape, axes along its extents),
        also when the centre of mass is offset (``CellConfig.object_com_offset``).
        """
        if not self._object_ids:
            return np.zeros((0, 4, 4))
        # PyBullet reports the pose of the inertial (centre-of-mass) frame, whose axes are the
        # body axes: the body origin is the centre of mass minus R @ the body-frame offset.
        states = [self._client.getBasePositionAndOrientation(b) for b in self._object_ids]
        poses = pose_from_pos_quat([s[0] for s in states], [s[1] for s in states])
        offsets = np.stack(self._object_coms)
        poses[:, :3, 3] -= np.einsum("nij,nj->ni", poses[:, :3, :3], offsets)
        return poses

    def random_drop(
        self,
        object_set: str | Sequence[ObjectSpec],
        num_objects: int,
        rng: np.random.Generator,
        max_tries: int = 50,
    ) -> bool:
        """Drop random library objects on the table until a scene passes the acceptance rules.

        One try (the authors' data generation): move the arm to ``capture_joints``; pick
        ``num_objects`` distinct specs from the set; give each box a random cyclic permutation
        of its axes (any face can be the bottom; the spec is kept and the permutation is part
        of the pose, so body x or y may point up) and each object a random yaw (cylinders stay
        upright); draw the xy centres uniformly in a ``placement_square`` square centred on the
        workspace centre, redrawing any centre closer than ``min_object_distance`` to an
        earlier one; release every object ``drop_clearance`` above the table and step until
        settled. The scene is accepted when

        * it settled within ``settle_timeout`` (displacement and rotation over one
          ``settle_interval`` below ``settle_displacement`` / ``settle_rotation``);
        * every object's footprint lies inside the workspace footprint;
        * every object rests on the table: lowest point within ``max_bottom_gap`` of the table
          top, a face flat on it (within ``max_tilt``), in contact with the table, and no
          object supported by another (no object-object contact with a steep normal);
        * every object shows >= ``min_visible_fraction`` of its unoccluded pixel area in the
          wrist camera at the capture pose (valid-depth pixels of the full scene over the
          pixels of the object rendered alone).

        All randomness comes from ``rng``, so a seed fixes the result.

        Args:
            object_set: 'known', 'unknown', or a list of specs to draw from.
            num_objects: how many objects, >= 1 and <= the size of the set.
            rng: the random source.
            max_tries: tries before giving up, >= 1.

        Returns:
            True with the accepted scene in the world, or False (no objects left) after
            ``max_tries`` rejected tries.
        """
        library = (object_library(object_set) if isinstance(object_set, str)
                   else list(object_set))
        if not 1 <= num_objects <= len(library):
            raise ValueError(
                f"num_objects must be in [1, {len(library)}] for this set, got {num_objects}"
            )
        if max_tries < 1:
            raise ValueError(f"max_tries must be >= 1, got {max_tries}")
        for _ in range(max_tries):
            self.clear_objects()
            self._robot.reset_joints(self._config.capture_joints)
            picks = rng.choice(len(library), size=num_objects, replace=False)
            specs = [library[int(k)] for k in picks]
            poses = self._sample_drop_poses(specs, rng)
            if poses is None:
                continue
            self.spawn_objects(specs, poses)
            if self._settle() and self._scene_acceptable():
                return True
        self.clear_objects()
        return False

    # ------------------------------------------------------------------ camera
    def wrist_camera_pose(self) -> FloatArray:
        """(4, 4) float64 pose of ``depth_camera_link`` in the base frame [m], current joints."""
        hand = self._robot.link_pose(self._config.robot.hand_link)
        return hand @ self._camera.hand_to_camera_matrix

    def capture_camera_pose(self) -> FloatArray:
        """(4, 4) float64 camera pose [m] the arm would have at ``config.capture_joints``."""
        hand = self._robot.link_pose(self._config.robot.hand_link, self._config.capture_joints)
        return hand @ self._camera.hand_to_camera_matrix

    def render_camera(
        self, camera_pose: ArrayLike, rng: np.random.Generator | None = None
    ) -> CameraFrame:
        """Render a depth capture (ER_TINY_RENDERER, no GUI).

        Depth is linearised from the z-buffer and made NaN where nothing was rasterised or
        outside [min_depth, max_depth]. With ``rng``, noise is added: depth noise first (if
        ``camera.depth_noise``), then the appendix C.1 point noise on the back-projected points
        (``camera.point_noise_std``; ``depth`` is the image before point noise). Without
        ``rng`` the capture is exact.

        Args:
            camera_pose: (4, 4) pose of ``depth_camera_link`` (optical) in the base frame [m].
            rng: random source for the noise, or None for none.

        Returns:
            The capture; see :class:`~sim_bridge.cell.camera.CameraFrame`.
        """
        pose = np.asarray(camera_pose, dtype=np.float64)
        zbuffer, seg = self._render(pose)
        cam = self._camera
        depth = depth_from_zbuffer(zbuffer, cam.near_clip, cam.far_clip)
        if rng is not None and cam.depth_noise:
            depth = add_depth_noise(depth, cam.depth_noise_base, cam.depth_noise_scale, rng)
        with np.errstate(invalid="ignore"):
            depth[~((depth >= cam.min_depth) & (depth <= cam.max_depth))] = np.nan
        points = backproject_depth(depth, self._K)
        if rng is not None:
            points = add_point_noise(points, cam.point_noise_std, rng).astype(np.float32)
        labels = np.zeros(seg.shape, dtype=np.uint32)
        for i, body in enumerate(self._object_ids):
            labels[seg == body] = i + 1
        labels[np.isnan(depth)] = 0
        return CameraFrame(
            depth=depth.astype(np.float32),
            points=points,
            labels=labels,
            camera_info_K=self._K.copy(),
            camera_pose=pose.copy(),
        )

    # ----------------------------------------------------------------- helpers
    def _create_box(self, half_extents: ArrayLike, center: ArrayLike,
                    rgba: tuple[float, ...]) -> int:
        """A static box body; returns its id."""
        half = [float(h) for h in np.asarray(half_extents)]
        c = self._client
        return c.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half),
            baseVisualShapeIndex=c.createVisualShape(pybullet.GEOM_BOX, halfExtents=half,
                                                     rgbaColor=rgba),
            basePosition=[float(v) for v in np.asarray(center)],
        )

    def _render(self, camera_pose: FloatArray) -> tuple[FloatArray, NDArray[np.int64]]:
        """Raw render: (H, W) float64 z-buffer in [0, 1] and (H, W) int64 body ids (-1 none)."""
        cam = self._camera
        _, _, _, zbuffer, seg = self._client.getCameraImage(
            cam.width, cam.height,
            viewMatrix=opengl_view_matrix(camera_pose),
            projectionMatrix=self._projection,
            renderer=pybullet.ER_TINY_RENDERER,
            shadow=0,
        )
        shape = (cam.height, cam.width)
        return (np.asarray(zbuffer, dtype=np.float64).reshape(shape),
                np.asarray(seg, dtype=np.int64).reshape(shape))

    def _sample_drop_poses(self, specs: list[ObjectSpec],
                           rng: np.random.Generator) -> FloatArray | None:
        """(N, 4, 4) release poses for ``specs``, or None if the centres could not be spaced."""
        cfg = self._config
        center = np.asarray(cfg.geometry.workspace_center)
        half = cfg.placement_square / 2.0
        poses = np.empty((len(specs), 4, 4))
        centres: list[FloatArray] = []
        for i, spec in enumerate(specs):
            if spec.shape is ShapeClass.BOX:
                perm = _CYCLIC[int(rng.integers(3))]
                R0 = np.zeros((3, 3))
                R0[[0, 1, 2], list(perm)] = 1.0
                height = spec.extents[perm[2]]
            else:
                R0 = np.eye(3)
                height = spec.extents[2]
            R = rot_z(rng.uniform(0.0, 2.0 * np.pi)) @ R0
            for _ in range(_PLACEMENT_DRAWS):
                xy = center + rng.uniform(-half, half, size=2)
                if all(np.linalg.norm(xy - other) > cfg.min_object_distance
                       for other in centres):
                    break
            else:
                return None
            centres.append(xy)
            z = cfg.geometry.table_z + height / 2.0 + cfg.drop_clearance
            poses[i] = make_pose(R, [xy[0], xy[1], z])
        return poses

    def _settle(self) -> bool:
        """Step until the objects are at rest; False if they are not within the timeout."""
        cfg = self._config
        interval = max(1, round(cfg.settle_interval / cfg.time_step))
        max_intervals = max(1, round(cfg.settle_timeout / cfg.settle_interval))
        previous = self.object_poses()
        for _ in range(max_intervals):
            self.step(interval)
            current = self.object_poses()
            displacement = float(np.sum((current[:, :3, 3] - previous[:, :3, 3]) ** 2))
            relative = np.einsum("nji,njk->nik", previous[:, :3, :3], current[:, :3, :3])
            cos_angle = (np.trace(relative, axis1=1, axis2=2) - 1.0) / 2.0
            rotation = float(np.max(np.arccos(np.clip(cos_angle, -1.0, 1.0))))
            if displacement < cfg.settle_displacement and rotation < cfg.settle_rotation:
                return True
            previous = current
        return False

    def _scene_acceptable(self) -> bool:
        """The workspace, resting and visibility rules of :meth:`random_drop`."""
        cfg = self._config
        poses = self.object_poses()
        bounds = cfg.workspace_bounds
        for spec, pose in zip(self._object_specs, poses, strict=True):
            low, high = _world_extent(spec, pose)
            if np.any(low[:2] < bounds[:2, 0]) or np.any(high[:2] > bounds[:2, 1]):
                return False
            if abs(low[2] - cfg.geometry.table_z) > cfg.max_bottom_gap:
                return False
            if _tilt(spec, pose[:3, :3]) > cfg.max_tilt:
                return False
        c = self._client
        for i, body in enumerate(self._object_ids):
            if not c.getContactPoints(bodyA=body, bodyB=self._table_id):
                return False
            for other in self._object_ids[i + 1:]:
                contacts = c.getContactPoints(bodyA=body, bodyB=other)
                if any(abs(contact[7][2]) > _SUPPORT_NORMAL_Z for contact in contacts):
                    return False
        return self._all_visible()

    def _all_visible(self) -> bool:
        """Whether every object shows enough of its unoccluded area from the current camera.

        The unoccluded area of object i is rendered with the other objects parked out of
        view; the physics state is snapshotted and restored around it (no step is taken, and
        the robot's controller is left as it is).
        """
        pose = self.wrist_camera_pose()
        visible = self.render_camera(pose).labels
        c = self._client
        state = c.saveState()
        try:
            for i, body in enumerate(self._object_ids):
                for other in self._object_ids:
                    if other != body:
                        c.resetBasePositionAndOrientation(other, _PARK_POSITION, (0, 0, 0, 1))
                _, seg = self._render(pose)
                c.restoreState(stateId=state)
                alone = int(np.count_nonzero(seg == body))
                seen = int(np.count_nonzero(visible == i + 1))
                if alone == 0 or seen < self._config.min_visible_fraction * alone:
                    return False
            return True
        finally:
            c.restoreState(stateId=state)
            c.removeState(state)


def _world_extent(spec: ObjectSpec, pose: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Axis-aligned bounds (low (3,), high (3,)) of an object's exact geometry [m]."""
    R, t = pose[:3, :3], pose[:3, 3]
    if spec.shape is ShapeClass.BOX:
        reach = np.abs(R) @ spec.half_extents
    else:
        radius, half_height = spec.extents[0] / 2.0, spec.extents[2] / 2.0
        axis = R[:, 2]
        reach = np.abs(axis) * half_height + radius * np.sqrt(np.clip(1.0 - axis**2, 0.0, 1.0))
    return t - reach, t + reach


def _tilt(spec: ObjectSpec, R: FloatArray) -> float:
    """Angle [rad] between vertical and the nearest face normal an object can stand on."""
    if spec.shape is ShapeClass.BOX:
        return float(math.acos(min(1.0, float(np.max(np.abs(R[2, :]))))))
    return float(math.acos(min(1.0, abs(float(R[2, 2])))))
