"""``kill -9`` of ``sqpd generate`` at a seeded random moment, then the same command again: the
directory ends byte-identical to an uninterrupted run's (issue 12, item 4).

Both runs are real ``sqpd generate`` processes. The killed one gets SIGKILL (with its worker
processes: the whole process group, as a crash of the machine's session would) at a moment drawn
from a seeded generator after its first tuple exists; the test checks that the kill really cut
the run short before comparing. A second test stages what a kill *during* a write leaves (a
half-written temporary, the tuples of a sequence whose marker is missing) and resumes over it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sqpd_core.data.dataset import tuple_paths

pytestmark = [pytest.mark.sim, pytest.mark.slow]

TUPLES = 10
ARGS = ["generate", "--tuples", str(TUPLES), "--objects", "1-2", "--seed", "21", "--pushes", "3",
        "--no-cloud"]
KILL_SEED = 2026  # the draw of the kill moment
RUN_TIMEOUT_S = 240.0  # generous: the machine is shared


def _generate(out: Path, workers: int) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "sqpd_core.cli", *ARGS, "--out", str(out),
                             "--workers", str(workers)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)


def _finish(proc: subprocess.Popen) -> None:
    _, err = proc.communicate(timeout=RUN_TIMEOUT_S)
    assert proc.returncode == 0, err.decode()


def _files(directory: Path) -> dict[str, bytes]:
    """Every file of the directory, hidden ones included (a leftover temporary fails)."""
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir())}


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("uninterrupted") / "ref"
    _finish(_generate(out, workers=1))
    assert len(tuple_paths(out)) == TUPLES
    return out


def test_sigkill_at_a_random_moment_then_rerun_gives_the_same_bytes(reference: Path,
                                                                    tmp_path: Path) -> None:
    out = tmp_path / "killed"
    proc = _generate(out, workers=2)
    deadline = time.monotonic() + RUN_TIMEOUT_S
    while not (out.is_dir() and tuple_paths(out)):  # after some files exist
        assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
        assert time.monotonic() < deadline, "no tuple written in time"
        time.sleep(0.02)
    delay = float(np.random.default_rng(KILL_SEED).uniform(0.0, 1.0))
    time.sleep(delay)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(30)
    assert proc.returncode == -signal.SIGKILL
    markers = sorted(out.glob("*.done"))
    written = len(tuple_paths(out))
    assert written < TUPLES, f"the run finished within {delay:.2f} s: the kill cut nothing short"
    print(f"killed {delay:.3f} s after the first tuple: {written} tuples, {len(markers)} markers")

    _finish(_generate(out, workers=2))
    assert _files(out) == _files(reference)


def test_a_half_written_temporary_and_an_uncommitted_sequence_are_redone(reference: Path,
                                                                        tmp_path: Path) -> None:
    """What a kill during a write leaves: sequence 0 committed, sequence 1's first tuple
    complete but no marker, its second one half-written under its temporary name."""
    out = tmp_path / "staged"
    out.mkdir()
    ref = _files(reference)
    for name in ("generate.json", "000000.done", *(n for n in ref if n.startswith("000000_"))):
        (out / name).write_bytes(ref[name])
    (out / "000001_00.npz").write_bytes(ref["000001_00.npz"])
    (out / ".000001_01.npz.k1ll3d.tmp").write_bytes(ref["000001_01.npz"][:100])
    _finish(_generate(out, workers=1))
    assert _files(out) == ref
