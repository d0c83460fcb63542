"""A command that brings up the node graph stops it on SIGINT (Ctrl-C) and on SIGTERM (what
`kill`, systemd and CI runners send): `sqpd task` is signalled once its planner serves, exits
with 130 and one line, and leaves none of the node processes it started running, and writes
no report."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest

from sqpd_core.cli import EXIT_INTERRUPTED

pytestmark = [pytest.mark.ros, pytest.mark.sim]

#: Wall-clock limits [s]: the graph coming up, and the command ending after the signal (its
#: nodes get 15 s each to stop on SIGINT before SIGKILL).
UP_TIMEOUT = 240.0
STOP_TIMEOUT = 120.0


def _children(pid: int) -> list[int]:
    """Direct child processes of ``pid`` (Linux procfs)."""
    return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]


def _sigint_by_default() -> None:
    """In the child before exec: SIGINT to its default, so that Python installs its Ctrl-C
    handler even where this test runs with SIGINT ignored (a background job of a script
    inherits it ignored, see the README)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_sqpd_task_stops_its_nodes_on_a_signal(tmp_path: Path, sig: signal.Signals) -> None:
    sqpd = shutil.which("sqpd")
    assert sqpd is not None, "sqpd is not on PATH: `source env.sh`"
    run_dir, report = tmp_path / "run", tmp_path / "report.json"
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}  # its own domain
    proc = subprocess.Popen([sqpd, "task", "singulation", "--trials", "2", "--planner", "random",
                             "--run-dir", str(run_dir), "--json", str(report)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                            preexec_fn=_sigint_by_default)
    try:
        planner_log = run_dir / "mpc_planner.log"
        deadline = time.monotonic() + UP_TIMEOUT
        while not (planner_log.is_file() and "serving /sqpd/run_task" in planner_log.read_text()):
            assert proc.poll() is None, proc.communicate()[0]
            assert time.monotonic() < deadline, "mpc_planner did not come up"
            time.sleep(0.5)
        nodes = _children(proc.pid)
        assert len(nodes) == 6, nodes  # sim_bridge, 3 perception nodes, executor, planner
        proc.send_signal(sig)
        output = proc.communicate(timeout=STOP_TIMEOUT)[0]
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == EXIT_INTERRUPTED, output
    assert "sqpd task: interrupted" in output and "Traceback" not in output, output
    assert [pid for pid in nodes if _alive(pid)] == [], output
    assert not report.exists()
