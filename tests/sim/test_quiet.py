"""PyBullet's native prints (import banner, ``argv[0]=`` per connect) never reach the terminal.

Each case runs in a fresh interpreter with stdout and stderr captured as pipes (what a user's
terminal or a CI log would receive), so output written by C straight to fds 1/2 is seen too.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytestmark = pytest.mark.sim

REPO = Path(__file__).resolve().parents[2]
PYBULLET_NOISE = ("argv[0]", "pybullet build time")

#: A world with a scene (SimWorld and the robot's kinematic copy both connect), then one frame.
_SIM_WORLD_SCRIPT = textwrap.dedent(
    """
    import numpy as np
    from sim_bridge.cell.config import CameraConfig, CellConfig
    from sim_bridge.cell.world import SimWorld

    rng = np.random.default_rng(0)
    with SimWorld(CellConfig(), CameraConfig()) as world:
        assert world.random_drop("known", 2, rng)
        world.render_camera(world.wrist_camera_pose(), rng)
    print("world done")
    """
)

#: The helper itself: C-level output inside the block (unflushed printf included) is dropped,
#: output before and after it is kept, in order.
_HELPER_SCRIPT = textwrap.dedent(
    """
    import ctypes, os
    from sim_bridge.quiet import native_output_silenced

    libc = ctypes.CDLL(None)
    print("before", flush=True)
    with native_output_silenced():
        os.write(1, b"fd1-inside\\n")
        os.write(2, b"fd2-inside\\n")
        libc.printf(b"printf-inside-no-newline")
        print("python-inside")
    os.write(2, b"fd2-after\\n")
    print("after", flush=True)
    """
)


def _run(argv: list[str]) -> subprocess.CompletedProcess[str]:
    out = subprocess.run(argv, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return out


def _assert_quiet(out: subprocess.CompletedProcess[str]) -> None:
    for noise in PYBULLET_NOISE:
        assert noise not in out.stdout, f"{noise!r} on stdout:\n{out.stdout}"
        assert noise not in out.stderr, f"{noise!r} on stderr:\n{out.stderr}"


def test_eval_dynamics_with_the_pybullet_backend_prints_only_its_table(tmp_path: Path) -> None:
    figures = tmp_path / "eval.json"
    out = _run([sys.executable, "-m", "sqpd_core.cli", "eval", "dynamics",
                "--data", "tests/data/push_small", "--models", "pybullet", "--limit", "3",
                "--json", str(figures)])
    _assert_quiet(out)
    lines = out.stdout.splitlines()
    assert lines[0].startswith("3 tuples;") and lines[-1].startswith("| pybullet |")
    assert len(lines) == 5  # caption, blank, header, rule, one model
    report = json.loads(figures.read_text())
    assert report["num_tuples"] == 3
    assert report["models"]["pybullet"]["count"] == 3


def test_creating_a_sim_world_prints_nothing_from_pybullet() -> None:
    out = _run([sys.executable, "-c", _SIM_WORLD_SCRIPT])
    _assert_quiet(out)
    assert out.stdout == "world done\n"


def test_the_helper_drops_native_output_inside_the_block_only() -> None:
    out = _run([sys.executable, "-c", _HELPER_SCRIPT])
    assert out.stdout == "before\nafter\n"
    assert out.stderr == "fd2-after\n"
