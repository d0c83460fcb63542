"""The compute budget of a PredictPush request and its slicing (sqpd_core.dynamics.rollout).

parse_request refuses K*H*N above ``max_work`` with a message naming the budget (both sides of
the bound); split_request cuts a request into slices of whole sequences whose rollouts,
concatenated, are the request's rollout.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sqpd_core.dynamics import RequestError, create_backend, parse_request, rollout
from sqpd_core.dynamics.rollout import split_request
from sqpd_core.geometry import pose_to_pos_quat, se2_pose

TABLE_Z = 0.243
HYPOTHESIS = settings(max_examples=100, deadline=None, database=None)


def _fields(k: int, h: int, n: int, seed: int = 0) -> dict:
    """A valid request of K sequences of H ABSOLUTE pushes on N upright boxes in a row."""
    rng = np.random.default_rng(seed)
    poses = np.stack([se2_pose(0.33 + 0.07 * i, rng.uniform(-0.1, 0.1), rng.uniform(-3, 3))
                      for i in range(n)])
    poses[:, 2, 3] = TABLE_Z + 0.03
    positions, quaternions = pose_to_pos_quat(poses)
    actions = np.column_stack([rng.uniform(0.25, 0.6, k * h), rng.uniform(-0.15, 0.15, k * h),
                               np.full(k * h, TABLE_Z + 0.02), rng.uniform(-np.pi, np.pi, k * h)])
    return {"positions": positions, "quaternions": quaternions, "sizes": np.full((n, 3), 0.03),
            "e1": np.full(n, 0.2), "e2": np.full(n, 0.2), "action_frame": 0, "horizon": h,
            "actions": actions.reshape(-1)}


def _parse(k: int, h: int, n: int, max_work: int | None, seed: int = 0):
    return parse_request(*_fields(k, h, n, seed).values(), table_z=TABLE_Z, max_objects=16,
                         max_rows=100_000, max_work=max_work)


def test_the_budget_accepts_its_bound_and_refuses_one_step_more() -> None:
    assert _parse(25, 2, 4, max_work=200).work == 200
    with pytest.raises(RequestError) as refused:
        _parse(25, 2, 4, max_work=199)
    assert str(refused.value).startswith("K*H*N = 25*2*4 = 200 object-steps exceed the compute "
                                         "budget max_work = 199")
    assert _parse(25, 2, 4, max_work=None).work == 200  # no budget


def test_the_47_s_request_of_the_issue_is_refused_by_the_default_budget() -> None:
    with pytest.raises(RequestError, match=r"= 320000 object-steps exceed the compute budget "
                                           r"max_work = 30000"):
        _parse(20000, 1, 16, max_work=30000)


@HYPOTHESIS
@given(k=st.integers(1, 60), h=st.integers(1, 4), n=st.integers(1, 5),
       slice_work=st.integers(1, 400))
def test_slices_are_whole_sequences_in_order_within_the_slice_budget(
        k: int, h: int, n: int, slice_work: int) -> None:
    request = _parse(k, h, n, max_work=None)
    slices = split_request(request, slice_work)
    np.testing.assert_array_equal(np.concatenate([s.actions for s in slices]), request.actions)
    for part in slices:
        assert part.objects is request.objects and part.frame is request.frame
        assert part.work <= slice_work or part.num_sequences == 1
    assert len(slices) == -(-k // max(1, slice_work // (h * n)))  # as few as the budget allows


def test_split_rejects_a_budget_below_one() -> None:
    with pytest.raises(ValueError, match="slice_work"):
        split_request(_parse(2, 1, 1, max_work=None), 0)


@pytest.mark.parametrize("backend", ["static", "sqpdnet"])
def test_the_rollouts_of_the_slices_are_the_rollout_of_the_request(backend: str) -> None:
    options = {"precision": "float32", "num_threads": 1} if backend == "sqpdnet" else {}
    model = create_backend(backend, **options)
    request = _parse(37, 3, 4, max_work=None, seed=4)
    whole = rollout(model, request)
    sliced = np.concatenate([rollout(model, s) for s in split_request(request, 100)])
    assert len(split_request(request, 100)) == 5  # 8 sequences of 12 object-steps per slice
    np.testing.assert_allclose(sliced, whole, rtol=0.0, atol=1e-6)
    if backend == "sqpdnet":
        moved = np.linalg.norm(whole[:, -1, :, :2, 3] - request.objects.poses[:, :2, 3], axis=-1)
        assert moved.max() > 0.01  # the pushes really move objects
