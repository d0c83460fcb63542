"""The artifacts shipped in git: the small seeded split and the trained dynamics checkpoints.

Regenerate the split with the command in ``tests/data/push_small/generate.json`` (see
``tests/data/README.md``); the checkpoints with ``scripts/reproduce_dynamics.sh``
(``sqpd_core/assets/README.md``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sqpd_core.data.dataset import iter_split, tuple_paths
from sqpd_core.dynamics import create_backend
from sqpd_core.dynamics.checkpoints import shipped_checkpoint
from sqpd_core.dynamics.evaluation import evaluate_models

SPLIT = Path(__file__).resolve().parents[1] / "data" / "push_small"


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


def test_shipped_sqpdnet_beats_the_no_motion_baseline_on_the_small_split() -> None:
    tuples = list(iter_split(SPLIT))
    models = {"sqpdnet": create_backend("sqpdnet"),
              "static": create_backend("static")}
    report = evaluate_models(models, tuples)["models"]
    assert report["sqpdnet"]["pos_err_cm"] < 0.6 * report["static"]["pos_err_cm"]
