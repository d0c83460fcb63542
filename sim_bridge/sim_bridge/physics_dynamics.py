"""The ``pybullet`` dynamics backend: physics simulation of the given superquadrics (appendix E.3).

For each of K scenes, the N superquadrics are dropped into a fresh PyBullet world (the cell's
workspace table, no robot) as convex meshes, and the push is executed by a kinematic pusher the
size of the Panda's closed fingers moving ``distance`` along the push line at the primitive's
quasi-static speed. The baseline knows the cell (table and object friction; the table height comes
with the scene, ``ObjectSet.table_z``) but not the objects' masses: it assumes ``density`` for
every object, as it would for recognised shapes on the real cell.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_bridge.cell.config import CellConfig
from sim_bridge.quiet import connect_direct, pybullet
from sqpd_core.dynamics.interface import ObjectSet, PushBatch
from sqpd_core.geometry import matrix_to_quat, pose_from_pos_quat
from sqpd_core.superquadrics import superquadric_mesh, superquadric_volume


@dataclass(frozen=True)
class PhysicsBaselineConfig:
    """How the baseline simulates a push."""

    density: float = 660.0  # assumed density of every object [kg/m³] (the library's 585–737)
    pusher_half_extents: tuple[float, float, float] = (0.01, 0.011, 0.03)  # closed fingers [m]
    pusher_clearance: float = 0.005  # pusher bottom above the push point [m] (finger corner)
    push_speed: float = 0.05  # [m/s], the primitive's quasi-static speed
    settle_time: float = 0.5  # simulated after the push, pusher lifted away [s]
    mesh_resolution: int = 6  # superquadric mesh lattice segments per axis


class PyBulletDynamics:
    """DynamicsModel: each scene of a batch is simulated in PyBullet (DIRECT, stepped)."""

    name = "pybullet"

    def __init__(self, cell: CellConfig | None = None,
                 config: PhysicsBaselineConfig | None = None) -> None:
        self._cell = cell or CellConfig()
        self._config = config or PhysicsBaselineConfig()

    def predict(self, poses: np.ndarray, objects: ObjectSet, push: PushBatch) -> np.ndarray:
        """See :class:`sqpd_core.dynamics.DynamicsModel`; (K, N, 4, 4) float64, base frame."""
        out = np.empty_like(poses)
        for k in range(len(poses)):
            out[k] = self._simulate(poses[k], objects, push.start[k], float(push.yaw[k]))
        return out

    def _simulate(self, poses: np.ndarray, objects: ObjectSet, start: np.ndarray,
                  yaw: float) -> np.ndarray:
        cell, cfg = self._cell, self._config
        distance = cell.geometry.push_distance
        client = connect_direct()
        try:
            client.setGravity(0.0, 0.0, cell.gravity)
            client.setPhysicsEngineParameter(fixedTimeStep=cell.time_step,
                                             numSolverIterations=cell.solver_iterations,
                                             deterministicOverlappingPairs=1)
            half = np.asarray(cell.table_size) / 2
            table = client.createMultiBody(
                0.0, client.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half.tolist()),
                basePosition=cell.table_center_at(objects.table_z).tolist())
            client.changeDynamics(table, -1, lateralFriction=cell.table_lateral_friction)
            bodies = []
            quats = matrix_to_quat(poses[:, :3, :3])
            for i in range(objects.num_objects):
                vertices, _ = superquadric_mesh(objects.sizes[i], objects.e1[i], objects.e2[i],
                                                cfg.mesh_resolution)
                shape = client.createCollisionShape(pybullet.GEOM_MESH,
                                                    vertices=vertices.tolist())
                mass = cfg.density * float(superquadric_volume(objects.sizes[i], objects.e1[i],
                                                               objects.e2[i]))
                body = client.createMultiBody(mass, shape, basePosition=poses[i, :3, 3].tolist(),
                                              baseOrientation=quats[i].tolist())
                client.changeDynamics(body, -1, lateralFriction=cell.object_lateral_friction,
                                      spinningFriction=cell.object_spinning_friction)
                bodies.append(body)
            pusher_z = start[2] + cfg.pusher_clearance + cfg.pusher_half_extents[2]
            orientation = client.getQuaternionFromEuler((0.0, 0.0, yaw))
            pusher = client.createMultiBody(
                1.0, client.createCollisionShape(pybullet.GEOM_BOX,
                                                 halfExtents=list(cfg.pusher_half_extents)),
                basePosition=[start[0], start[1], pusher_z], baseOrientation=orientation)
            hold = client.createConstraint(pusher, -1, -1, -1, pybullet.JOINT_FIXED, [0, 0, 0],
                                           [0, 0, 0], [start[0], start[1], pusher_z],
                                           childFrameOrientation=orientation)
            direction = np.array([np.cos(yaw), np.sin(yaw), 0.0])
            steps = int(round(distance / cfg.push_speed / cell.time_step))
            for s in range(1, steps + 1):
                target = np.array([start[0], start[1], pusher_z]) + direction * (
                    distance * s / steps)
                client.changeConstraint(hold, target.tolist(), orientation, maxForce=500.0)
                client.stepSimulation()
            client.removeConstraint(hold)
            client.removeBody(pusher)
            for _ in range(int(round(cfg.settle_time / cell.time_step))):
                client.stepSimulation()
            states = [client.getBasePositionAndOrientation(b) for b in bodies]
            return pose_from_pos_quat([s[0] for s in states], [s[1] for s in states])
        finally:
            client.disconnect()
