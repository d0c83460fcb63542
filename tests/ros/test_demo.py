"""`sqpd demo` as a newcomer runs it (`make demo` runs the same command): the whole cell comes up
as the single-process `cell`, a task runs closed-loop, one line per MPC step, a report, a clean
stop; and the live view as a person sees it: headless chromium opens the viewer during the run
and its screenshot shows the table and the recognised objects.
"""

from __future__ import annotations

import html
import json
import re
import shutil
import socket
import subprocess
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from sqpd_ros.browser import browser_missing
from sqpd_ros.demo import EXIT_TASK_FAILED

pytestmark = pytest.mark.ros

#: live_view's table colour [RGB 0-255] and how far a lit pixel of it may be from it.
TABLE_RGB = np.array([200, 190, 170])
TABLE_TOLERANCE = 25
#: What the screenshot must show: this many table pixels and this many strongly coloured
#: pixels (the objects' meshes and segments) in the 3D view. A viewer that has not loaded, or
#: has loaded without data, shows under 100 of either (measured on a blank loading screen).
MIN_TABLE_PIXELS = 5000
MIN_COLOURED_PIXELS = 1000


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _scene_pixels(png: Path) -> tuple[int, int]:
    """(table pixels, strongly coloured pixels) in the screenshot's 3D view area."""
    image = (mpimg.imread(png)[..., :3] * 255).astype(int)
    view = image[60:-130, :]  # below the viewer's top bar, above its step log and time line
    table = int((np.abs(view - TABLE_RGB).max(axis=-1) < TABLE_TOLERANCE).sum())
    coloured = int(((view.max(axis=-1) - view.min(axis=-1)) > 120).sum())
    return table, coloured


@pytest.mark.skipif(browser_missing() is not None, reason=str(browser_missing()))
def test_demo_runs_the_cell_reports_and_the_browser_shows_the_scene(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    sqpd = shutil.which("sqpd")
    assert sqpd is not None, "sqpd is not on PATH: `source env.sh`"
    argv = [sqpd, "demo", "--task", "singulation", "--seed", "0", "--max-steps", "1",
            "--screenshot", "--out", str(out), "--web-port", str(_free_port()),
            "--grpc-port", str(_free_port())]
    run = subprocess.run(argv, capture_output=True, text=True, timeout=900)
    transcript = run.stdout + run.stderr
    assert run.returncode in (0, EXIT_TASK_FAILED), transcript
    lines = run.stdout.splitlines()
    assert any(line.startswith("graph up after") and "live view: http://" in line
               for line in lines), transcript
    assert any(re.match(r"step 0: push from \(", line) for line in lines), transcript
    result = lines[-1]
    verdict = "SUCCESS" if run.returncode == 0 else "FAILURE"
    assert re.match(rf"singulation: {verdict}( \(\w+\))? after 1 pushes", result), transcript
    assert "Traceback" not in transcript, transcript

    summary = json.loads((out / "summary.json").read_text())
    assert summary["result_line"] == result
    assert summary["mode"] == "the single-process cell"
    assert summary["node_exit_codes"] == {"cell": 0}, "the cell did not stop cleanly on SIGINT"
    assert summary["steps"] == 1 and len(summary["steps_detail"]) == 1
    assert 0 < summary["time_to_first_push_s"] < summary["wall_s"]
    assert summary["success"] == (run.returncode == 0)
    assert (out / "params.yaml").is_file() and (out / "logs" / "cell.log").is_file()

    page = (out / "index.html").read_text()
    for name in ("step_00.png", "live_view.png"):
        assert (out / name).stat().st_size > 10_000, name
        assert f"src='{name}'" in page
    assert html.escape(summary["result_line"]) in page

    table, coloured = _scene_pixels(out / "live_view.png")
    assert table >= MIN_TABLE_PIXELS, f"the table is not in the live view ({table} px)"
    assert coloured >= MIN_COLOURED_PIXELS, f"no objects in the live view ({coloured} px)"

