"""sqpd_core.kinematics (the Franka arms built in pinocchio from Franka's DH table) against the
simulator's Panda: pybullet_data's ``franka_panda/panda.urdf``, whose hand link is ``panda_hand``,
posed by PyBullet's own forward kinematics (``PandaRobot.link_pose``)."""

from __future__ import annotations

import numpy as np
import pytest

from sim_bridge.cell.robot import PandaRobot
from sim_bridge.cell.robot_config import RobotConfig
from sim_bridge.quiet import connect_direct
from sqpd_core.geometry import invert_pose, matrix_to_quat
from sqpd_core.kinematics import ARM_IDS, FRANKA_LIMITS, arm_model

pytestmark = pytest.mark.sim

NUM_CONFIGURATIONS = 200


@pytest.fixture(scope="module")
def panda() -> PandaRobot:
    return PandaRobot(connect_direct(), RobotConfig())


def _random_joints(arm_id: str, count: int, rng: np.random.Generator) -> np.ndarray:
    """(count, 7) float64 joint angles [rad], uniform inside ``arm_id``'s position limits."""
    limits = FRANKA_LIMITS[arm_id]
    return rng.uniform(limits.lower, limits.upper, size=(count, 7))


def _differences(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Position [m] and rotation angle [rad] between two (4, 4) poses."""
    # 2 atan2(|v|, |w|) of the relative quaternion: exact near 0, where arccos of the trace is not
    x, y, z, w = matrix_to_quat((invert_pose(a) @ b)[:3, :3])
    angle = 2.0 * np.arctan2(np.linalg.norm([x, y, z]), abs(w))
    return float(np.linalg.norm(a[:3, 3] - b[:3, 3])), float(angle)


def test_hand_pose_matches_the_simulated_panda(panda: PandaRobot) -> None:
    """200 random configurations inside the Panda's limits (seed 0). Measured: largest hand
    position difference 1.1e-07 m, largest orientation difference 6.1e-07 rad. The same model
    against pinocchio's own FK of the same URDF differs by 6e-12 m, so what is left here is
    PyBullet's single-precision link state, not the model."""
    arm = arm_model("panda")
    assert arm.joint_names == panda.joint_names[:7]
    rng = np.random.default_rng(0)
    position, rotation = [], []
    for q in _random_joints("panda", NUM_CONFIGURATIONS, rng):
        dp, dr = _differences(arm.hand_pose(q), panda.link_pose("panda_hand", q))
        position.append(dp)
        rotation.append(dr)
    print(f"max hand difference: {max(position):.2e} m, {max(rotation):.2e} rad")
    assert max(position) < 1e-6
    assert max(rotation) < 1e-6


@pytest.mark.parametrize("link", [f"panda_link{i}" for i in range(0, 9)])
def test_every_link_frame_matches_the_urdf(panda: PandaRobot, link: str) -> None:
    arm = arm_model("panda")
    for q in _random_joints("panda", 20, np.random.default_rng(1)):
        dp, dr = _differences(arm.frame_pose(link, q), panda.link_pose(link, q))
        assert dp < 1e-6 and dr < 1e-6, (link, dp, dr)


def test_the_fr3_shares_the_kinematics_with_its_own_limits() -> None:
    panda, fr3 = arm_model("panda"), arm_model("fr3")
    assert fr3.joint_names == tuple(f"fr3_joint{i}" for i in range(1, 8))
    assert (fr3.base_frame, fr3.hand_frame) == ("fr3_link0", "fr3_hand")
    q = _random_joints("fr3", 1, np.random.default_rng(2))[0]
    np.testing.assert_allclose(fr3.hand_pose(q), panda.hand_pose(q), atol=1e-15)
    assert fr3.limits != panda.limits
    np.testing.assert_array_equal(fr3.model.upperPositionLimit, FRANKA_LIMITS["fr3"].upper)
    np.testing.assert_array_equal(fr3.model.velocityLimit, FRANKA_LIMITS["fr3"].velocity)
    assert not panda.within_limits(np.array([0.0, 0.0, 0.0, -1.0, 0.0, 4.0, 0.0]))
    assert fr3.within_limits(np.array([0.0, 0.0, 0.0, -1.0, 0.0, 4.0, 0.0]))


def test_bad_input_is_refused() -> None:
    assert set(ARM_IDS) == {"panda", "fr3"}
    with pytest.raises(ValueError, match="arm_id 'ur5' unknown"):
        arm_model("ur5")
    arm = arm_model("panda")
    for bad in (np.zeros(6), np.full(7, np.nan)):
        with pytest.raises(ValueError, match="7 finite joint angles"):
            arm.hand_pose(bad)
    with pytest.raises(ValueError, match="unknown frame"):
        arm.frame_pose("panda_link9", np.zeros(7))
