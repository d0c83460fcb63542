"""A :class:`~sqpd_core.dynamics.interface.DynamicsModel` over the ``/sqpd/predict_push`` service.

The MPC core (:func:`sqpd_core.planning.mpc.plan_push`) asks its model for one push step at a
time, for K sequences at once: ``predict(poses, objects, push)`` with the K sequences' current
poses. A PredictPush request carries ONE initial scene and K sequences of H pushes, so the
adapter is bound to the scene of one MPC step and keeps, for every sequence, the absolute pushes
that led from that scene to each state it returned. A call is answered by sending, for each
sequence, that history plus the new push (ABSOLUTE rows), and taking the last step of the
rollout:

- horizon 1 (moving, singulation, interactive moving): all K candidates of the step go in ONE
  request of K rows;
- horizon H > 1 (grasping): plan_push's later pushes are drawn against the predicted poses, so
  step h is one request of K (h + 1) rows that re-predicts the h earlier steps (the backends are
  deterministic). A sequence the core cut before step h (its pose did not advance) has a shorter
  history; sequences are grouped by history length, one request per group.

A call where every sequence is at the scene itself starts a new round of sequences (plan_push's
stuck rule plans the step again with longer ones, K may differ). A state the adapter did not
produce is refused (ValueError): the adapter serves one plan_push call on one scene. Every
failure of the service (no answer after the caller's retries, an answer with ``success =
false``, an answer of the wrong size) raises :class:`DynamicsUnavailableError` with the reason.

No rclpy here: the service round trip is the ``call`` the node passes in.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from sqpd_core.dynamics.interface import ObjectSet, PushBatch
from sqpd_core.geometry import pose_from_pos_quat, pose_to_pos_quat
from sqpd_interfaces.msg import Superquadric
from sqpd_interfaces.srv import PredictPush
from sqpd_ros.conversions import superquadric_msg


class DynamicsUnavailableError(RuntimeError):
    """The dynamics service gave no usable answer; the message says why."""


def scene_messages(objects: ObjectSet) -> list[Superquadric]:
    """The scene's objects as Superquadric messages (id = index), base frame."""
    position, quaternion = pose_to_pos_quat(objects.poses)
    return [superquadric_msg(i, position[i], quaternion[i], objects.sizes[i], objects.e1[i],
                             objects.e2[i]) for i in range(objects.num_objects)]


class ServiceDynamics:
    """DynamicsModel over PredictPush for the MPC step on ``scene`` (see the module docstring).

    Args:
        call: sends one request and returns its response; raises TimeoutError (or a subclass)
            when none came after its own retries.
        scene: the observed scene of this MPC step, base frame.

    Attributes:
        elapsed_s: wall time spent in ``call`` so far [s].
        calls: requests sent. rows: action rows sent.
    """

    name = "predict_push_service"

    def __init__(self, call: Callable[[PredictPush.Request], PredictPush.Response],
                 scene: ObjectSet) -> None:
        self._call = call
        self._scene = scene
        self._messages = scene_messages(scene)
        # Per sequence: (state (N, 4, 4), absolute rows (h, 4) that lead to it from the scene).
        self._known: list[list[tuple[np.ndarray, np.ndarray]]] = []
        self.elapsed_s = 0.0
        self.calls = 0
        self.rows = 0

    def predict(self, poses: np.ndarray, objects: ObjectSet, push: PushBatch) -> np.ndarray:
        """(K, N, 4, 4) float64 poses after ``push`` from ``poses`` (K, N, 4, 4), base frame."""
        k_count = len(poses)
        if not self._known or np.array_equal(poses, np.broadcast_to(self._scene.poses,
                                                                    poses.shape)):
            # Every sequence at the scene: a new round of sequences (the stuck rule's).
            self._known = [[(self._scene.poses, np.zeros((0, 4)))] for _ in range(k_count)]
        if len(self._known) != k_count:
            raise ValueError(f"{k_count} sequences, the adapter serves {len(self._known)}")
        rows = np.column_stack([push.start, push.yaw])
        histories = [self._history(k, poses[k]) for k in range(k_count)]
        out = np.empty_like(poses)
        for length in sorted({len(h) for h in histories}):
            members = np.array([k for k in range(k_count) if len(histories[k]) == length])
            actions = np.stack([np.vstack([histories[k], rows[k]]) for k in members])
            out[members] = self._rollout(actions)[:, -1]
            for j, k in enumerate(members):
                self._known[k].append((out[k].copy(), actions[j]))
        return out

    def _history(self, k: int, state: np.ndarray) -> np.ndarray:
        """(h, 4) absolute rows that lead sequence ``k`` from the scene to ``state``."""
        for known, rows in reversed(self._known[k]):
            if np.array_equal(known, state):
                return rows
        raise ValueError(f"sequence {k}: a state this adapter did not predict")

    def _rollout(self, actions: np.ndarray) -> np.ndarray:
        """(G, H, N, 4, 4) float64 poses after each of the H pushes of ``actions`` (G, H, 4)."""
        g, h = actions.shape[:2]
        n = self._scene.num_objects
        request = PredictPush.Request(objects=self._messages,
                                      action_frame=PredictPush.Request.ABSOLUTE, horizon=h,
                                      actions=actions.reshape(-1))
        t0 = time.perf_counter()
        try:
            response = self._call(request)
        except TimeoutError as err:
            raise DynamicsUnavailableError(str(err)) from None
        finally:
            self.elapsed_s += time.perf_counter() - t0
            self.calls += 1
            self.rows += g * h
        if not response.success:
            raise DynamicsUnavailableError(f"/sqpd/predict_push refused the request: "
                                      f"{response.message}")
        flat = np.asarray(response.poses, dtype=np.float64)
        if ((response.num_sequences, response.horizon, response.num_objects) != (g, h, n)
                or flat.size != g * h * n * 7):
            raise DynamicsUnavailableError(
                f"/sqpd/predict_push answered K, H, N = {response.num_sequences}, "
                f"{response.horizon}, {response.num_objects} with {flat.size} numbers for a "
                f"request of {g}, {h}, {n}")
        flat = flat.reshape(g, h, n, 7)
        return pose_from_pos_quat(flat[..., :3], flat[..., 3:])
