"""Known answers of the dynamics evaluator (sqpd_core.dynamics.evaluation).

Scenes are built by hand, and the models are scripted: each turns every object about the base z
axis by a fixed angle and shifts it by a fixed planar vector, so every error has a value worked
out on paper. Yaws sit next to ±180 deg so that an evaluator without its angle wrap is off by
about 360 deg.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import re
from pathlib import Path

import numpy as np
import pytest

from sqpd_core import provenance
from sqpd_core.commands import register_eval
from sqpd_core.data.dataset import PushTuple, save_tuple
from sqpd_core.data.objects import ShapeClass
from sqpd_core.dynamics.checkpoints import shipped_checkpoint
from sqpd_core.dynamics.evaluation import evaluate_model, evaluate_models, push_errors
from sqpd_core.dynamics.interface import DynamicsModel, ObjectSet, PushBatch
from sqpd_core.dynamics.plots import footprint, plot_predictions
from sqpd_core.dynamics.static import StaticModel
from sqpd_core.geometry import make_pose, rot_z, so3_exp

TABLE_Z = 0.243  # [m], base frame
HALF_HEIGHT = 0.03  # [m]
SIDEWAYS = so3_exp([np.pi / 2, 0.0, 0.0])  # a box lying on its side: body y points up


class _Scripted:
    """Moves every object by the same planar motion: ``T -> [[Rot(z, turn) R, t + (dx, dy,
    0)]]``, i.e. it turns each object about its own vertical axis."""

    def __init__(self, name: str, turn_deg: float,
                 shift_m: tuple[float, float] = (0.0, 0.0)) -> None:
        self.name = name
        self.turn = np.radians(turn_deg)
        self.shift = np.array([*shift_m, 0.0])

    def predict(self, poses: np.ndarray, objects: ObjectSet, push: PushBatch) -> np.ndarray:
        del objects, push
        out = poses.copy()
        out[..., :3, :3] = rot_z(self.turn) @ poses[..., :3, :3]
        out[..., :3, 3] += self.shift
        return out


def _pose(x: float, y: float, yaw_deg: float, body: np.ndarray | None = None) -> np.ndarray:
    """(4, 4) float64 pose, base frame: at (x, y) on the table, yaw [deg] about base z."""
    R = rot_z(np.radians(yaw_deg)) @ (np.eye(3) if body is None else body)
    return make_pose(R, np.array([x, y, TABLE_Z + HALF_HEIGHT]))


def _tuple(before: list[np.ndarray], after: list[np.ndarray], sequence: int = 0) -> PushTuple:
    """A push tuple of boxes with the given (4, 4) poses before and after the push."""
    n = len(before)
    return PushTuple(
        names=np.array([f"box{i}" for i in range(n)]),
        shape_class=np.full(n, ShapeClass.BOX, np.uint8),
        sizes=np.full((n, 3), HALF_HEIGHT), e1=np.full(n, 0.2), e2=np.full(n, 0.2),
        poses_before=np.stack(before), poses_after=np.stack(after),
        push_start=np.array([0.3, 0.0, TABLE_Z + 0.015]), push_yaw=np.array(0.0),
        push_distance=np.array(0.1), table_z=np.array(TABLE_Z),
        cloud=np.zeros((0, 3), np.float32), cloud_labels=np.zeros(0, np.uint8),
        seed=np.array(0), sequence=np.array(sequence), step=np.array(0),
    )


def _orientation_error(model: DynamicsModel, item: PushTuple) -> float:
    """Orientation error [deg] of the tuple's single object."""
    result = evaluate_model(model, [item])
    return float(result["overall"]["orientation_deg"]["mean"])


# An object at yaw +179 deg that turns +2 deg, to -179 deg: it crosses ±180 deg.
ACROSS = _tuple([_pose(0.4, 0.0, 179.0)], [_pose(0.4, 0.0, -179.0)])


@pytest.mark.parametrize(("turn_deg", "expected_deg"), [
    (2.0, 0.0),       # the right turn: lands on -179 deg = 181 deg
    (-358.0, 0.0),    # the same rotation, written the other way round
    (362.0, 0.0),     # and once more round
    (0.0, 2.0),       # no motion: off by the whole 2 deg turn
    (-2.0, 4.0),      # the wrong way: 177 deg against -179 deg
    (-178.0, 180.0),  # the opposite heading: the largest error there is
])
def test_orientation_error_across_plus_minus_pi(turn_deg: float, expected_deg: float) -> None:
    model = _Scripted(f"turn {turn_deg}", turn_deg)
    assert _orientation_error(model, ACROSS) == pytest.approx(expected_deg, abs=1e-9)


def test_no_motion_model_is_off_by_the_true_turn_across_pi() -> None:
    assert _orientation_error(StaticModel(), ACROSS) == pytest.approx(2.0, abs=1e-9)


def test_a_predicted_crossing_that_did_not_happen() -> None:
    """The object turns -2 deg (179 -> 177 deg) and the model says +2 deg (to -179 deg)."""
    item = _tuple([_pose(0.4, 0.0, 179.0)], [_pose(0.4, 0.0, 177.0)])
    assert _orientation_error(_Scripted("turn +2", 2.0), item) == pytest.approx(4.0, abs=1e-9)
    assert _orientation_error(StaticModel(), item) == pytest.approx(2.0, abs=1e-9)


def test_large_turns_of_opposite_sign_are_close() -> None:
    """The object turns +170 deg and the model says -170 deg: 20 deg apart, not 340 deg (the
    turns themselves need no wrap here; their difference does)."""
    item = _tuple([_pose(0.4, 0.0, 0.0)], [_pose(0.4, 0.0, 170.0)])
    assert _orientation_error(_Scripted("turn -170", -170.0), item) == pytest.approx(20.0,
                                                                                    abs=1e-9)


def test_yaw_of_a_box_lying_on_its_side_is_its_planar_yaw() -> None:
    """Lying on its side (body y up), the yaw is that of the planar frame, still wrapped."""
    item = _tuple([_pose(0.4, 0.0, -178.5, SIDEWAYS)], [_pose(0.4, 0.0, 178.5, SIDEWAYS)])
    assert _orientation_error(StaticModel(), item) == pytest.approx(3.0, abs=1e-9)
    assert _orientation_error(_Scripted("turn -3", -3.0), item) == pytest.approx(0.0, abs=1e-9)
    assert _orientation_error(_Scripted("turn +357", 357.0), item) == pytest.approx(0.0,
                                                                                   abs=1e-9)


def test_orientation_error_is_the_angle_between_predicted_and_true_turn() -> None:
    """Seeded random yaws and turns anywhere on the circle against ``arccos(cos(.))``, a
    formula with no wrap in it."""
    rng = np.random.default_rng(7)
    yaw, turn_gt, turn_pred = (rng.uniform(-np.pi, np.pi, (2, 50)) for _ in range(3))
    before = make_pose(rot_z(yaw), np.zeros(3))
    after = make_pose(rot_z(yaw + turn_gt), np.zeros(3))
    predicted = make_pose(rot_z(yaw + turn_pred), np.zeros(3))
    position, orientation = push_errors(before, after, predicted)
    assert position.shape == orientation.shape == (2, 50)
    np.testing.assert_allclose(orientation, np.degrees(np.arccos(np.cos(turn_pred - turn_gt))),
                               atol=1e-6)
    np.testing.assert_array_equal(position, 0.0)


def test_position_error_known_answers() -> None:
    """A 5 cm push along x; the model says (4, 3) cm: off by |(-1, 3)| cm = sqrt(10) cm."""
    item = _tuple([_pose(0.40, 0.0, 30.0)], [_pose(0.45, 0.0, 30.0)])
    result = evaluate_model(_Scripted("shift", 0.0, (0.04, 0.03)), [item])["overall"]
    assert result["position_cm"]["mean"] == pytest.approx(np.sqrt(10.0), rel=1e-12)
    assert result["orientation_deg"]["mean"] == pytest.approx(0.0, abs=1e-9)
    static = evaluate_model(StaticModel(), [item])["overall"]
    assert static["position_cm"]["mean"] == pytest.approx(5.0, rel=1e-12)


def test_errors_are_grouped_by_object_count_and_pooled_per_object() -> None:
    """One 1-object tuple and one 3-object tuple against the no-motion model.

    1 object: moved 5 cm, turned +2 deg across ±180 deg. 3 objects: moved 0, 3, 6 cm and turned
    0, +10 deg (-175 -> 175 deg, across ±180) and -20 deg. The overall figures pool the four
    objects (they are not the mean of the two groups).
    """
    single = _tuple([_pose(0.40, 0.00, 179.0)], [_pose(0.45, 0.00, -179.0)], sequence=1)
    triple = _tuple(
        [_pose(0.30, 0.10, 0.0), _pose(0.40, -0.10, -175.0), _pose(0.50, 0.00, 60.0)],
        [_pose(0.30, 0.10, 0.0), _pose(0.43, -0.10, 175.0), _pose(0.50, 0.06, 40.0)],
        sequence=2)
    result = evaluate_model(StaticModel(), [triple, single])
    assert result["num_tuples"] == 2
    assert sorted(result["by_num_objects"]) == ["1", "3"]
    one, three = result["by_num_objects"]["1"], result["by_num_objects"]["3"]
    assert one["count"] == 1 and three["count"] == 3
    assert one["position_cm"] == pytest.approx({"mean": 5.0, "std": 0.0}, abs=1e-9)
    assert one["orientation_deg"] == pytest.approx({"mean": 2.0, "std": 0.0}, abs=1e-9)
    assert three["position_cm"] == pytest.approx({"mean": 3.0, "std": np.sqrt(6.0)}, rel=1e-9)
    assert three["orientation_deg"] == pytest.approx(
        {"mean": 10.0, "std": np.std([0.0, 10.0, 20.0])}, rel=1e-9)
    overall = result["overall"]
    assert overall["count"] == 4
    assert overall["position_cm"] == pytest.approx(
        {"mean": 3.5, "std": np.std([5.0, 0.0, 3.0, 6.0])}, rel=1e-9)
    assert overall["orientation_deg"] == pytest.approx(
        {"mean": 8.0, "std": np.std([2.0, 0.0, 10.0, 20.0])}, rel=1e-9)


def test_evaluate_models_reports_every_model_on_the_same_tuples() -> None:
    models = {"static": StaticModel(), "turn": _Scripted("turn", 2.0, (0.05, 0.0))}
    report = evaluate_models(models, [ACROSS, ACROSS])
    assert report["num_tuples"] == 2 and list(report["models"]) == ["static", "turn"]
    turn = report["models"]["turn"]
    assert turn["count"] == 2
    assert turn["pos_err_cm"] == pytest.approx(5.0) and turn["pos_err_cm_std"] == pytest.approx(0)
    assert turn["rot_err_deg"] == pytest.approx(0.0, abs=1e-9)
    static = report["models"]["static"]
    assert static["rot_err_deg"] == pytest.approx(2.0, abs=1e-9)
    assert static["by_num_objects"]["1"]["rot_err_deg"] == pytest.approx(2.0, abs=1e-9)


def test_no_tuples_is_an_error() -> None:
    with pytest.raises(ValueError, match="no tuples"):
        evaluate_model(StaticModel(), [])


def test_eval_dynamics_command_writes_its_provenance(tmp_path: Path) -> None:
    data = tmp_path / "split"
    save_tuple(data, ACROSS)
    out = tmp_path / "out" / "eval.json"
    parser = argparse.ArgumentParser()
    register_eval(parser.add_subparsers())
    args = parser.parse_args(["eval", "dynamics", "--data", str(data), "--models",
                              "sqpdnet,static", "--json", str(out)])
    assert args.func(args) == 0
    report = json.loads(out.read_text())
    assert report["models"]["static"]["rot_err_deg"] == pytest.approx(2.0, abs=1e-9)
    record = report["provenance"]
    checkpoint = shipped_checkpoint("sqpdnet")
    assert record["checkpoints"] == {"sqpdnet": {
        "path": str(checkpoint.resolve()),
        "sha256": hashlib.sha256(checkpoint.read_bytes()).hexdigest()}}
    assert record["data"] == {"split": str(data.resolve())}
    assert record["seed"] is None and isinstance(record["command"], str)
    assert record["git_commit"] is None or re.fullmatch(r"[0-9a-f]{40}", record["git_commit"])
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\+00:00", record["date"])
    assert [p.name for p in out.parent.iterdir()] == ["eval.json"]  # no temporary file left


def test_a_failed_write_keeps_the_old_result(tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "result.json"
    provenance.write_json_atomic(path, {"figure": 1})

    def crash(*args: object, **kwargs: object) -> None:
        raise RuntimeError("crash while writing")

    monkeypatch.setattr(provenance.json, "dump", crash)
    with pytest.raises(RuntimeError, match="crash"):
        provenance.write_json_atomic(path, {"figure": 2})
    assert json.loads(path.read_text()) == {"figure": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["result.json"]


def _area(polygon: np.ndarray) -> float:
    """Shoelace area [m^2] of a (P, 2) counter-clockwise polygon."""
    x, y = polygon.T
    return float(0.5 * (x @ np.roll(y, -1) - y @ np.roll(x, -1)))


def test_footprints_are_rectangles_for_boxes_and_circles_for_upright_cylinders() -> None:
    size = np.array([0.03, 0.02, 0.05])
    box = footprint(_pose(0.4, 0.1, 30.0), size, ShapeClass.BOX)
    assert len(box) == 4 and _area(box) == pytest.approx(0.06 * 0.04, rel=1e-9)
    radius = np.array([0.02, 0.02, 0.05])
    upright = footprint(_pose(0.4, 0.1, 0.0), radius, ShapeClass.CYLINDER)
    np.testing.assert_allclose(np.linalg.norm(upright - [0.4, 0.1], axis=1), 0.02, rtol=1e-9)
    lying = footprint(_pose(0.4, 0.1, 0.0, so3_exp([0.0, np.pi / 2, 0.0])), radius,
                      ShapeClass.CYLINDER)  # axis along base x: a 10 cm x 4 cm rectangle
    assert _area(lying) == pytest.approx(0.10 * 0.04, rel=1e-9)


def test_the_prediction_strip_is_written(tmp_path: Path) -> None:
    models = {"turn": _Scripted("turn", 2.0), "static": StaticModel()}
    path = plot_predictions(models, [ACROSS], tmp_path / "strip.png", "known answers")
    assert path.stat().st_size > 10_000
