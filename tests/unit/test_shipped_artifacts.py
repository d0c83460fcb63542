"""The artifacts shipped in git: the small seeded split and the trained dynamics checkpoints.

Regenerate the split with the command in ``tests/data/push_small/generate.json`` (see
``tests/data/README.md``); the checkpoints with ``scripts/reproduce_dynamics.sh``
(``sqpd_core/assets/README.md``).

Accuracy regression. ``docs/results/shipped_models_push_small.json`` holds the figures of the
shipped checkpoints on the shipped split, written once by

    sqpd eval dynamics --data tests/data/push_small --models sqpdnet,mlp,static \\
        --json docs/results/shipped_models_push_small.json

The tests re-evaluate and hold every learned figure (position [cm] and orientation [deg], mean
and standard deviation, overall and per object count) to a band of +-10 % around the recorded
value. The band is two-sided on purpose: a figure more than 10 % *better* also fails, because
then the recorded results (and the README built on them) no longer describe the shipped model;
re-run the command above and commit the new file together with the change that moved the
figures. The no-motion baseline does not depend on any network, only on the data and the metric
code, so it must reproduce to 1e-9 (relative). Orderings held: both learned models strictly below
no-motion on position; SQPD-Net below no-motion on orientation, which the recorded figures show
(yaw 4.04 deg vs 4.89 deg; symmetry-aware 2.55 deg vs 3.40 deg). The MLP's yaw error (4.83 deg)
is within about 1 % of no-motion's and no ordering is claimed for it.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sqpd_core.data.dataset import iter_split, tuple_paths
from sqpd_core.dynamics import ObjectSet, PushBatch, create_backend
from sqpd_core.dynamics.checkpoints import shipped_checkpoint
from sqpd_core.dynamics.evaluation import evaluate_models
from sqpd_core.geometry import planar_frame, wrap_angle, yaw_of

REPO = Path(__file__).resolve().parents[2]
SPLIT = REPO / "tests" / "data" / "push_small"
RECORDED = REPO / "docs" / "results" / "shipped_models_push_small.json"
BAND = 0.10  # relative half-width of the accepted band around each recorded learned figure
STATIC_RTOL = 1e-9  # the no-motion figures are pure numpy on fixed data
METRICS = ("pos_err_cm", "rot_err_deg")
RECORDED_METRICS = (*METRICS, "pos_err_cm_std", "rot_err_deg_std")  # means and spreads
# bfloat16 vs float32 on this split (measured: means differ by < 0.1 %, single objects by at most
# 0.82 mm / 0.21 deg); the bounds leave room for another CPU's bf16 kernels.
BF16_MEAN_RTOL = 0.02
BF16_MAX_POS_M = 2e-3
BF16_MAX_ROT_DEG = 0.5
# The learned backends run on one torch thread (num_threads=1): K = 1 batches gain nothing from
# more, and on a shared 2-core machine the OpenMP pool only contends (about 6x slower).


@pytest.fixture(scope="module")
def tuples() -> list:
    return list(iter_split(SPLIT))


@pytest.fixture(scope="module")
def recorded() -> dict[str, Any]:
    return json.loads(RECORDED.read_text())


@pytest.fixture(scope="module")
def report(tuples: list) -> dict[str, Any]:
    models = {name: create_backend(name, num_threads=1, precision="float32")  # as recorded
              for name in ("sqpdnet", "mlp")}
    models["static"] = create_backend("static")
    return evaluate_models(models, tuples)


def test_the_small_split_is_complete_and_balanced() -> None:
    arguments = json.loads((SPLIT / "generate.json").read_text())
    tuples = list(iter_split(SPLIT))
    assert len(tuples) == len(tuple_paths(SPLIT)) == arguments["tuples"]
    counts = np.bincount([t.num_objects for t in tuples], minlength=5)[1:]
    assert counts.tolist() == [arguments["tuples"] // 4] * 4
    assert all(int(t.seed) == arguments["seed"] for t in tuples)
    assert all(t.cloud.shape == (2048, 3) for t in tuples)


@pytest.mark.parametrize("model", ["sqpdnet", "mlp"])
def test_shipped_checkpoints_carry_their_provenance(model: str) -> None:
    import torch

    data = torch.load(shipped_checkpoint(model), map_location="cpu", weights_only=True)
    provenance = data["provenance"]
    assert data["model"] == model
    assert "sqpd train dynamics" in provenance["command"]
    assert provenance["seed"] == 1 and provenance["num_train_tuples"] == 12000


def test_the_recorded_figures_are_of_this_split_and_these_checkpoints(recorded: dict,
                                                                     tuples: list) -> None:
    provenance = recorded["provenance"]
    assert Path(provenance["data"]["split"]).name == SPLIT.name
    assert recorded["num_tuples"] == len(tuples)
    assert set(recorded["models"]) == {"sqpdnet", "mlp", "static"}
    counts = {str(n): 50 * n for n in range(1, 5)}  # objects per count: 50 tuples of n objects
    for entry in recorded["models"].values():
        assert {n: s["count"] for n, s in entry["by_num_objects"].items()} == counts
    for model in ("sqpdnet", "mlp"):  # a re-trained checkpoint needs re-recorded figures
        digest = hashlib.sha256(shipped_checkpoint(model).read_bytes()).hexdigest()
        assert provenance["checkpoints"][model]["sha256"] == digest, model


def _figures(entry: dict, metric: str) -> dict[str, float]:
    """Overall and per-object-count values of ``metric`` in one model's report entry."""
    figures = {"overall": entry[metric]}
    figures |= {f"{n} objects": s[metric] for n, s in entry["by_num_objects"].items()}
    return figures


@pytest.mark.parametrize("metric", RECORDED_METRICS)
@pytest.mark.parametrize("model", ["sqpdnet", "mlp"])
def test_learned_figures_stay_within_the_band_of_the_recorded_ones(
    report: dict, recorded: dict, model: str, metric: str
) -> None:
    now = _figures(report["models"][model], metric)
    then = _figures(recorded["models"][model], metric)
    assert now.keys() == then.keys()
    outside = {k: (now[k], then[k]) for k in now
               if not (1 - BAND) * then[k] <= now[k] <= (1 + BAND) * then[k]}
    assert outside == {}, (
        f"{model} {metric} (now, recorded) outside +-{BAND:.0%}: {outside}; if intended, "
        "re-record docs/results/shipped_models_push_small.json (see the module docstring)")


@pytest.mark.parametrize("metric", RECORDED_METRICS)
def test_no_motion_figures_reproduce_exactly(report: dict, recorded: dict, metric: str) -> None:
    now = _figures(report["models"]["static"], metric)
    then = _figures(recorded["models"]["static"], metric)
    for key, value in then.items():
        assert now[key] == pytest.approx(value, rel=STATIC_RTOL), key


@pytest.mark.parametrize("model", ["sqpdnet", "mlp"])
def test_learned_models_beat_no_motion_on_position(report: dict, model: str) -> None:
    figures = report["models"]
    assert figures[model]["pos_err_cm"] < figures["static"]["pos_err_cm"]
    for n, entry in figures[model]["by_num_objects"].items():
        assert entry["pos_err_cm"] < figures["static"]["by_num_objects"][n]["pos_err_cm"], n


def test_sqpdnet_beats_no_motion_on_orientation_and_the_mlp_on_position(
    report: dict, recorded: dict
) -> None:
    then = recorded["models"]
    assert then["sqpdnet"]["rot_err_deg"] < then["static"]["rot_err_deg"]  # what was recorded
    now = report["models"]
    assert now["sqpdnet"]["rot_err_deg"] < now["static"]["rot_err_deg"]
    assert now["sqpdnet"]["pos_err_cm"] < now["mlp"]["pos_err_cm"]


def _planar(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(..., 4, 4) -> origins xy (..., 2) [m] and planar yaws (...) [rad]."""
    return poses[..., :2, 3], yaw_of(planar_frame(poses)[..., :3, :3])


def test_bfloat16_inference_stays_close_to_float32(tuples: list, report: dict) -> None:
    fp32 = create_backend("sqpdnet", num_threads=1, precision="float32")
    bf16 = create_backend("sqpdnet", precision="bfloat16", num_threads=1)
    position, rotation = [], []
    for t in tuples:
        objects = ObjectSet.before_push(t)
        push = PushBatch(t.push_start[None].astype(np.float64), np.array([float(t.push_yaw)]))
        xy_a, yaw_a = _planar(fp32.predict(t.poses_before[None], objects, push)[0])
        xy_b, yaw_b = _planar(bf16.predict(t.poses_before[None], objects, push)[0])
        position.append(np.linalg.norm(xy_a - xy_b, axis=-1))
        rotation.append(np.degrees(np.abs(wrap_angle(yaw_a - yaw_b))))
    position, rotation = np.concatenate(position), np.concatenate(rotation)
    assert position.max() > 0.0, "precision='bfloat16' must really change the arithmetic"
    assert position.max() <= BF16_MAX_POS_M
    assert rotation.max() <= BF16_MAX_ROT_DEG

    low = evaluate_models({"sqpdnet": bf16}, tuples)["models"]["sqpdnet"]
    full = report["models"]["sqpdnet"]
    for metric in METRICS:
        assert low[metric] == pytest.approx(full[metric], rel=BF16_MEAN_RTOL), metric
    assert low["rot_err_deg"] < report["models"]["static"]["rot_err_deg"]


@pytest.mark.parametrize(("name", "command", "kind"), [
    ("dgcnn_segmentation.pt", "sqpd train segmentation", "sqpd-segmentation"),
    ("recognition_net.pt", "sqpd train recognition", "sqpd-recognition"),
])
def test_shipped_perception_weights_are_small_and_carry_their_provenance(
        name: str, command: str, kind: str) -> None:
    """The learned perception weights (their accuracy: tests/unit/test_perception_learned.py)."""
    import torch

    from sqpd_core.dynamics.checkpoints import ASSETS

    path = ASSETS / name
    assert path.stat().st_size < 5 * 2**20
    data = torch.load(path, map_location="cpu", weights_only=True)
    assert data["format"] == kind
    provenance = data["provenance"]
    assert command in provenance["command"]
    assert provenance["seed"] == 1 and provenance["num_train_tuples"] == 12000
    assert Path(provenance["data"]["train"]).name == "train"
    assert provenance["git_commit"] and provenance["date"] and provenance["train_time_s"] > 0
    assert provenance["loop_config"]["threads"] == 1


def test_the_fine_tuned_checkpoint_is_the_studys_and_carries_its_provenance() -> None:
    """sqpdnet_shifted_dynamics.pt is what ``sqpd eval finetune --ship`` copied: the largest
    training size's fine-tuned run, started from the shipped checkpoint (README, "Recorded-data
    loop"); docs/results/finetune.json names it and holds one figure per size."""
    import torch

    from sqpd_core.dynamics.checkpoints import ASSETS

    study = json.loads((REPO / "docs" / "results" / "finetune.json").read_text())
    assert study["checkpoint"] == "sqpd_core/sqpd_core/assets/sqpdnet_shifted_dynamics.pt"
    data = torch.load(ASSETS / "sqpdnet_shifted_dynamics.pt", map_location="cpu",
                      weights_only=True)
    provenance = data["provenance"]
    assert data["model"] == "sqpdnet" and "sqpd eval finetune" in provenance["command"]
    assert Path(provenance["train_config"]["init_checkpoint"]).name == "sqpdnet_dynamics.pt"
    assert provenance["num_train_tuples"] == study["pushes"][-1]
    for kind in ("finetuned", "scratch"):
        for figure in ("pos_err_cm", "rot_sym_err_deg"):
            assert len(study[kind][figure]) == len(study["pushes"])
    assert study["label_error"]["registration"]["count_labelled"] > 0
    assert study["pushes"] == sorted(study["pushes"])
