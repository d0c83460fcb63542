"""The soak report (``sqpd bench --soak``): growth from the sample after the warm-up trial to the
last, per node; an exited node's missing samples are skipped."""

from __future__ import annotations

import os

import pytest

from sqpd_ros.soak import rss_mb, summarize_soak

pytestmark = pytest.mark.ros


def test_growth_is_measured_after_the_warm_up_trial() -> None:
    samples = [{"t_s": 10.0, "trial": 0, "a": 100.0, "b": 50.0},
               {"t_s": 20.0, "trial": 1, "a": 180.0, "b": 52.0},
               {"t_s": 30.0, "trial": 2, "a": 181.5, "b": None},
               {"t_s": 40.0, "trial": 3, "a": 183.0, "b": 53.0}]
    report = summarize_soak(0.7, "singulation", "sqpdnet", samples,
                            ["success", "max_steps", "success", "fell_off"], {})
    soak = report["soak"]
    assert soak["trials"] == 4 and soak["successes"] == 2
    assert soak["failures"] == {"fell_off": 1, "max_steps": 1}
    assert soak["memory_mb"]["a"] == {"after_warmup": 180.0, "end": 183.0, "growth": 3.0,
                                      "max": 183.0}
    assert soak["memory_mb"]["b"]["growth"] == pytest.approx(1.0)
    assert soak["wall_s"] == 40.0


def test_rss_of_this_process_and_of_none() -> None:
    mine = rss_mb(os.getpid())
    assert mine is not None and 10 < mine < 100_000
    assert rss_mb(2**22 + 12345) is None  # beyond pid_max: no such process
