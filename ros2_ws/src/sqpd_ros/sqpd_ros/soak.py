"""``sqpd bench --soak MINUTES``: whole tasks repeated for MINUTES through the node graph (every
node its own process, on sim time, as ``sqpd task`` runs them), with every node's memory
sampled after each trial: does anything grow?

The first trial warms up (models loaded, caches filled, allocator pools sized), so growth is
measured from the sample after it to the last one. Memory is the resident set size (VmRSS of
``/proc/<pid>/status``) of each node process. Not in CI: it runs for as long as asked.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import rclpy
from tqdm import tqdm

from sqpd_core.cell import CellGeometry
from sqpd_core.planning.costs import GRASP_TASKS
from sqpd_core.planning.grasp import GraspConfig, GraspPlanner
from sqpd_core.provenance import run_record, utc_now
from sqpd_ros.runner import driver_context, use_own_domain
from sqpd_ros.task_goal import TASK_KINDS
from sqpd_ros.task_trials import TrialConfig, _Client, _Graph, _start_graph, _trial, _wait_graph

#: A trial's scene seeds are ``seed + i``; this bounds i (the soak stops at its deadline).
MAX_TRIALS = 100_000


def rss_mb(pid: int) -> float | None:
    """Resident set size [MiB] of process ``pid``; None once it has exited."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except FileNotFoundError:
        return None
    return None


def run_soak(minutes: float, task: str = "singulation", planner: str = "sqpdnet", seed: int = 0,
             run_dir: Path = Path("logs/soak")) -> dict:
    """Repeat ``task`` trials for ``minutes`` [wall]; the memory report.

    Returns ``{"minutes", "trials", "successes", "failures", "memory_mb": {node: {"after_warmup",
    "end", "growth", "max"}}, "samples": [{"t_s", "trial", node: MiB ...}], ...}``.
    """
    if minutes <= 0:
        raise ValueError(f"--soak minutes must be > 0, got {minutes}")
    use_own_domain()
    config = TrialConfig(task=task, trials=MAX_TRIALS, seed=seed, planner=planner,
                         run_dir=run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    provenance = run_record(data={"run_dir": run_dir}, seed=seed)
    cell = CellGeometry()
    grasp = GraspPlanner(GraspConfig()) if TASK_KINDS[task] in GRASP_TASKS else None
    graph = _Graph()
    context = driver_context()
    client = None
    samples: list[dict] = []
    outcomes: list[str] = []
    t0 = time.monotonic()
    deadline = t0 + 60.0 * minutes
    try:
        _start_graph(config, graph)
        client = _Client(context)
        _wait_graph(client, config, graph)
        with tqdm(total=round(60 * minutes), desc=f"soak {task} / {planner}", unit="s") as bar:
            trial = 0
            while time.monotonic() < deadline and trial < MAX_TRIALS:
                record = _trial(client, config, trial, cell, grasp)
                outcomes.append("success" if record["success"] else str(record["failure"]))
                samples.append({"t_s": time.monotonic() - t0, "trial": trial,
                                **{name: rss_mb(p.pid) for name, p in graph.processes.items()}})
                if graph.dead():
                    raise RuntimeError(f"nodes exited during the soak: {graph.dead()}; logs in "
                                       f"{run_dir}")
                bar.n = min(round(time.monotonic() - t0), bar.total)
                bar.refresh()
                trial += 1
    finally:
        if client is not None:
            client.destroy()
        rclpy.try_shutdown(context=context)
        graph.stop()
    return summarize_soak(minutes, task, planner, samples, outcomes, provenance)


def summarize_soak(minutes: float, task: str, planner: str, samples: list[dict],
                   outcomes: list[str], provenance: dict) -> dict:
    """The report of :func:`run_soak` from its per-trial memory samples (first = warm-up)."""
    nodes = [k for k in (samples[0] if samples else {}) if k not in ("t_s", "trial")]
    memory = {}
    for node in nodes:
        values = np.array([s[node] for s in samples if s[node] is not None], dtype=np.float64)
        warm = values[1] if len(values) > 1 else values[0]
        memory[node] = {"after_warmup": float(warm), "end": float(values[-1]),
                        "growth": float(values[-1] - warm), "max": float(values.max())}
    return {"soak": {"minutes": minutes, "task": task, "planner": planner,
                     "trials": len(outcomes), "successes": outcomes.count("success"),
                     "failures": {o: outcomes.count(o) for o in sorted(set(outcomes))
                                  if o != "success"},
                     "wall_s": samples[-1]["t_s"] if samples else 0.0,
                     "memory_mb": memory},
            "samples": samples, "finished": utc_now(), "provenance": provenance}
