"""sqpd_core.provenance.atomic_output: a writer killed at any moment leaves the old file whole."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from sqpd_core.provenance import (
    TEMPORARY_SUFFIX,
    atomic_output,
    remove_stale_temporaries,
    save_figure,
)

# Writes half of the new file, says so, then waits to be killed.
WRITER = """
import sys, time
from sqpd_core.provenance import atomic_output
with atomic_output(sys.argv[1]) as tmp, tmp.open("wb") as stream:
    stream.write(b"new" * 1000)
    stream.flush()
    print("half written", flush=True)
    time.sleep(60)
"""


def test_sigkill_while_writing_leaves_the_old_file_and_one_stale_temporary(
        tmp_path: Path) -> None:
    path = tmp_path / "result.npz"
    path.write_bytes(b"old")
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE)
    assert proc.stdout is not None and proc.stdout.readline() == b"half written\n"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(30)
    assert path.read_bytes() == b"old"
    stale = [p for p in tmp_path.iterdir() if p != path]
    assert len(stale) == 1 and stale[0].name.startswith(".result.npz.")
    assert stale[0].suffix == TEMPORARY_SUFFIX
    assert list(tmp_path.glob("*.npz")) == [path]  # a listing by suffix never sees it
    assert remove_stale_temporaries(tmp_path) == stale
    assert list(tmp_path.iterdir()) == [path]


def test_a_block_that_raises_keeps_the_old_file_and_no_temporary(tmp_path: Path) -> None:
    path = tmp_path / "last.pt"
    path.write_bytes(b"old")
    with pytest.raises(RuntimeError, match="crash"), atomic_output(path) as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError("crash")
    assert path.read_bytes() == b"old" and list(tmp_path.iterdir()) == [path]


def test_the_new_file_replaces_the_old_one_readable_by_others(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "result.json"
    with atomic_output(path) as tmp:
        assert tmp.parent == path.parent and not path.exists()
        tmp.write_text("{}")
    assert path.read_text() == "{}" and path.stat().st_mode & 0o777 == 0o644
    assert list(path.parent.iterdir()) == [path]


def test_save_figure_writes_the_format_its_suffix_names(tmp_path: Path) -> None:
    figure = Figure()
    FigureCanvasAgg(figure)
    figure.add_subplot().plot([0, 1], [1, 0])
    png, pdf = save_figure(figure, tmp_path / "a.png"), save_figure(figure, tmp_path / "a.pdf")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and pdf.read_bytes()[:5] == b"%PDF-"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.pdf", "a.png"]
