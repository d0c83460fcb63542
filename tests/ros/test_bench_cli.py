"""``sqpd bench`` end to end (static backend: the figures' structure, not their values)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros


def test_bench_writes_service_and_inprocess_percentiles(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    subprocess.run([sys.executable, "-m", "sqpd_core.cli", "bench", "--backend", "static",
                    "--calls", "3", "--json", str(out)], check=True, timeout=180,
                   capture_output=True)
    full = json.loads(out.read_text())
    assert len(full["runs"]) == 1 and full["runs"][0]["settings"] == {}  # not a learned backend
    report = full["predict_push"]
    assert report == full["runs"][0]["predict_push"]
    assert set(report) == {"K300_H1_N4", "K500_H3_N4"}
    for case in report.values():
        assert 0 < case["inprocess_p50_ms"] <= case["inprocess_p99_ms"]
        assert 0 < case["service_p50_ms"] <= case["service_p99_ms"]


def test_bench_refuses_a_malformed_setting() -> None:
    result = subprocess.run([sys.executable, "-m", "sqpd_core.cli", "bench", "--setting",
                             "float16:2"], timeout=60, capture_output=True, text=True)
    assert result.returncode == 2 and "PRECISION:THREADS[:DEVICE]" in result.stderr
