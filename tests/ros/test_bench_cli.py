"""``sqpd bench`` end to end (static backend: the figures' structure, not their values), with a
short load run of 4 concurrent clients: every request sent is answered, none lost; and
``sqpd bench --plan`` on one scene of two tasks (shipped SQPD-Net)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros


def test_bench_writes_service_and_inprocess_percentiles_and_the_load(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    run = subprocess.run([sys.executable, "-m", "sqpd_core.cli", "bench", "--backend", "static",
                          "--calls", "3", "--clients", "4", "--duration", "5",
                          "--json", str(out)], timeout=300, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    full = json.loads(out.read_text())
    assert len(full["runs"]) == 1 and full["runs"][0]["settings"] == {}  # not a learned backend
    report = full["predict_push"]
    assert report == full["runs"][0]["predict_push"]
    assert set(report) == {"K300_H1_N4", "K500_H3_N4"}
    for case in report.values():
        assert 0 < case["inprocess_p50_ms"] <= case["inprocess_p99_ms"]
        assert 0 < case["service_p50_ms"] <= case["service_p99_ms"]
    load = full["load"]
    assert {"clients", "duration_s", "sent", "answered", "failed", "lost", "p50_ms",
            "p99_ms"} <= set(load)
    assert (load["clients"], load["duration_s"]) == (4, 5.0) and "heavy" not in load
    assert load["sent"] == load["answered"] > 4 and load["lost"] == load["failed"] == 0
    assert len(load["answered_per_client"]) == 4 and min(load["answered_per_client"]) > 0
    assert 0 < load["p50_ms"] <= load["p99_ms"] <= load["max_ms"]
    assert "| 4 | K300_H1_N4 |" in run.stdout  # the load table


def test_bench_refuses_a_malformed_setting() -> None:
    result = subprocess.run([sys.executable, "-m", "sqpd_core.cli", "bench", "--setting",
                             "float16:2"], timeout=60, capture_output=True, text=True)
    assert result.returncode == 2 and "PRECISION:THREADS[:DEVICE]" in result.stderr


def test_bench_refuses_heavy_clients_without_load_clients() -> None:
    result = subprocess.run([sys.executable, "-m", "sqpd_core.cli", "bench", "--backend",
                             "static", "--heavy", "1"], timeout=60, capture_output=True,
                            text=True)
    assert result.returncode != 0 and "--heavy needs --clients" in result.stderr


def test_plan_bench_times_and_breaks_down_mpc_steps(tmp_path: Path) -> None:
    out = tmp_path / "plan.json"
    run = subprocess.run([sys.executable, "-m", "sqpd_core.cli", "bench", "--plan", "1",
                          "--plan-tasks", "singulation,grasping_clutter", "--json", str(out)],
                         timeout=600, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    report = json.loads(out.read_text())
    assert list(report["tasks"]) == ["singulation", "grasping_clutter"]
    assert [(t["K"], t["H"]) for t in report["tasks"].values()] == [(300, 1), (500, 3)]
    for step in report["steps"]:
        parts = sum(step[p] for p in ("prediction_ms", "collision_ms", "grasp_ms", "other_ms"))
        assert abs(parts - step["plan_ms"]) < 1e-6 * step["plan_ms"]
        assert step["prediction_ms"] > 0 and step["collision_ms"] > 0 and step["sequences"] > 0
        assert step["candidates"] > step["rejected"] >= 0
    grasp = report["steps"][1]
    assert grasp["sequences"] == 500 and grasp["grasp_ms"] > 0
    assert report["steps"][0]["grasp_ms"] == 0.0
    assert "| grasping_clutter | 500 | 3 |" in run.stdout


def test_plan_bench_refuses_an_unknown_task() -> None:
    result = subprocess.run([sys.executable, "-m", "sqpd_core.cli", "bench", "--plan", "1",
                             "--plan-tasks", "stacking"], timeout=60, capture_output=True,
                            text=True)
    assert result.returncode != 0 and "--plan-tasks stacking unknown" in result.stderr
