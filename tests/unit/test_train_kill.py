"""``kill -9`` of ``sqpd train dynamics`` at a seeded random moment, then the same command again:
the final checkpoints equal an uninterrupted run's (issue 12, item 4).

Both runs are real ``sqpd train dynamics`` processes on the shipped 200-tuple split, one torch
thread. The killed one gets SIGKILL at a moment drawn from a seeded generator after its first
``last.pt`` exists; the test checks that the kill cut the run short. The resumed run must end with
the same weights, optimiser state and per-epoch validation losses as the uninterrupted one (the
shuffling and noise come from one explicit generator saved in ``last.pt``; the schedule is a
function of the epoch), and leave no temporary file behind.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from sqpd_core.dynamics.training import BEST_CHECKPOINT, LAST_CHECKPOINT, LOG_FILE

pytestmark = pytest.mark.slow

DATA = Path(__file__).resolve().parents[1] / "data" / "push_small"
EPOCHS = 30
KILL_SEED = 7  # the draw of the kill moment
RUN_TIMEOUT_S = 300.0  # generous: the machine is shared
TOLERANCE = {"rtol": 1e-6, "atol": 1e-7}


def _train(out: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "sqpd_core.cli", "train", "dynamics",
                             "--train", str(DATA), "--val", str(DATA), "--out", str(out),
                             "--epochs", str(EPOCHS), "--batch-size", "16", "--threads", "1",
                             "--seed", "5"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)


def _finish(proc: subprocess.Popen) -> None:
    _, err = proc.communicate(timeout=RUN_TIMEOUT_S)
    assert proc.returncode == 0, err.decode()


def _load(path: Path) -> dict:
    return torch.load(path, map_location="cpu", weights_only=True)


def _assert_same_tensors(a: dict, b: dict, what: str) -> None:
    assert a.keys() == b.keys(), what
    for key in a:
        if isinstance(a[key], dict):
            _assert_same_tensors(a[key], b[key], f"{what}.{key}")
        elif isinstance(a[key], torch.Tensor):
            np.testing.assert_allclose(a[key].numpy(), b[key].numpy(), **TOLERANCE,
                                       err_msg=f"{what}.{key}")
        else:
            assert a[key] == b[key], f"{what}.{key}"


def test_sigkill_at_a_random_moment_then_rerun_ends_with_the_same_checkpoint(
        tmp_path: Path) -> None:
    straight, killed = tmp_path / "straight", tmp_path / "killed"
    reference = _train(straight)  # both at once: the same load on both
    proc = _train(killed)
    deadline = time.monotonic() + RUN_TIMEOUT_S
    while not (killed / LAST_CHECKPOINT).exists():  # after the first epoch is saved
        assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
        assert time.monotonic() < deadline, "no checkpoint written in time"
        time.sleep(0.02)
    delay = float(np.random.default_rng(KILL_SEED).uniform(0.0, 2.0))
    time.sleep(delay)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(30)
    assert proc.returncode == -signal.SIGKILL
    done = len(_load(killed / LAST_CHECKPOINT)["training"]["history"])
    assert done < EPOCHS and not (killed / LOG_FILE).exists(), "the kill cut nothing short"
    print(f"killed {delay:.3f} s after the first checkpoint, after epoch {done} of {EPOCHS}")

    _finish(_train(killed))
    _finish(reference)
    for name in (LAST_CHECKPOINT, BEST_CHECKPOINT):
        a, b = _load(killed / name), _load(straight / name)
        _assert_same_tensors(a["state_dict"], b["state_dict"], f"{name} weights")
        assert a["metrics"]["epoch"] == b["metrics"]["epoch"], name
    a, b = _load(killed / LAST_CHECKPOINT), _load(straight / LAST_CHECKPOINT)
    _assert_same_tensors(a["training"]["optimizer"], b["training"]["optimizer"], "optimizer")
    assert torch.equal(a["training"]["rng"], b["training"]["rng"])
    log_a, log_b = (json.loads((d / LOG_FILE).read_text()) for d in (killed, straight))
    np.testing.assert_allclose([h["val_loss"] for h in log_a["history"]],
                               [h["val_loss"] for h in log_b["history"]], **TOLERANCE)
    assert sorted(p.name for p in killed.iterdir()) == sorted(p.name for p in straight.iterdir())
