"""``sqpd bench --plan SCENES``: the planning time of one MPC step, broken down, per task.

What ``mpc_planner`` does in one step, without the closed loop around it: for every task, the
scenes of ``sqpd task`` (the same seeds, object sets and counts, dropped by ``sim_bridge`` over
``/sim/reset_scene``) are planned on with :func:`~sqpd_core.planning.mpc.plan_push` at the
sizes the planning-time targets are set for: K = 300, H = 1 (moving, singulation, interactive
moving) and K = 500, H = 3 with the grasp checks (both grasping tasks), the dynamics over
``/sqpd/predict_push`` from a ``dynamics_server`` process as in the planner node. Each step's
wall time is split into the service round trips (prediction), the grasp checks (grasp), the
pushes' sweep collision and workspace checks (collision) and the rest (sampling, costs,
messages).

The planner plans on the true shapes and poses that the reset reports, not on recognised ones
(a recognised scene has the same number of objects and similar sizes; perception's own time is
in ``sqpd task``'s ``perception_ms``). The simulator runs at real time with a slow camera, so it
takes little CPU from the planner. One step per task is planned first and not counted (the
server's first batches of a shape are slower).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import rclpy
from tqdm import tqdm

from sqpd_core.cell import CellGeometry
from sqpd_core.dynamics.features import shape_class_from_exponents
from sqpd_core.dynamics.interface import ObjectSet
from sqpd_core.planning.costs import GRASP_TASKS
from sqpd_core.planning.grasp import GraspConfig, GraspPlanner
from sqpd_core.planning.mpc import MPCConfig, plan_push
from sqpd_core.planning.push_sampler import MPC_TIP_RATIO, PushSamplerConfig
from sqpd_core.provenance import run_record
from sqpd_interfaces.srv import PredictPush
from sqpd_ros.client import call_service
from sqpd_ros.runner import driver_context, use_own_domain
from sqpd_ros.service_dynamics import ServiceDynamics
from sqpd_ros.task_goal import TASK_KINDS
from sqpd_ros.task_trials import TrialConfig, _Client, _Graph, _reset

#: Task -> (K sequences, H pushes) that the planning-time targets are set for.
PLAN_CASES = {"moving": (300, 1), "singulation": (300, 1), "interactive_moving": (300, 1),
              "grasping_clutter": (500, 3), "grasping_large": (500, 3)}
#: The parts of a step's time, in report order.
PARTS = ("plan_ms", "prediction_ms", "collision_ms", "grasp_ms", "other_ms")
#: sim_bridge's pace while the bench plans [simulated s per wall s] and its camera rate [Hz]:
#: enough to serve resets, little CPU.
SIM_PACE, SIM_CAMERA_RATE = 1.0, 0.5


def _stats(values: list[float]) -> dict:
    a = np.asarray(values, dtype=np.float64)
    return {"p50": float(np.percentile(a, 50)), "p90": float(np.percentile(a, 90)),
            "mean": float(a.mean()), "max": float(a.max()), "n": len(a)}


def _step(client: _Client, objects: ObjectSet, task, grasp: GraspPlanner | None, k: int, h: int,
          cell: CellGeometry, rng: np.random.Generator) -> dict:
    """One timed MPC step on ``objects``: its parts [ms] and how many candidates it had."""
    def call(request: PredictPush.Request) -> PredictPush.Response:
        return call_service(client.predict, request,
                            lambda t: client.executor.spin_once(timeout_sec=t), timeout=60.0,
                            resend_after=10.0)

    model = ServiceDynamics(call, objects)
    config = MPCConfig(num_sequences=k, horizon=h, cell=cell,
                       sampler=PushSamplerConfig(tip_ratio=MPC_TIP_RATIO))
    grasp_before = grasp.elapsed_s if grasp is not None else 0.0
    t0 = time.perf_counter()
    plan = plan_push(model, objects, shape_class_from_exponents(objects.e1, objects.e2), task,
                     config, rng, grasp)
    plan_s = time.perf_counter() - t0
    grasp_s = grasp.elapsed_s - grasp_before if grasp is not None else 0.0
    collision_s = plan.collision_s if plan is not None else plan_s - model.elapsed_s - grasp_s
    return {"plan_ms": 1e3 * plan_s, "prediction_ms": 1e3 * model.elapsed_s,
            "collision_ms": 1e3 * collision_s, "grasp_ms": 1e3 * grasp_s,
            "other_ms": 1e3 * (plan_s - model.elapsed_s - collision_s - grasp_s),
            "sequences": len(plan.costs) if plan is not None else 0,
            "candidates": plan.num_candidates if plan is not None else 0,
            "rejected": plan.num_rejected if plan is not None else 0}


def run_plan_bench(scenes: int, seed: int = 0, tasks: tuple[str, ...] = tuple(PLAN_CASES),
                   backend: str = "sqpdnet", run_dir: Path = Path("logs/bench_plan")) -> dict:
    """Time ``scenes`` MPC steps per task (see the module docstring).

    Returns:
        ``{"tasks": {task: {"K", "H", "objects", "plan_ms": {"p50", "p90", "mean", "max", "n"},
        "prediction_ms": .., "collision_ms": .., "grasp_ms": .., "other_ms": .., "sequences_p50",
        "candidates_p50"}}, "steps": [...], "config": {...}, "provenance": {...}}``.
    """
    if scenes < 1:
        raise ValueError(f"--plan needs SCENES >= 1, got {scenes}")
    unknown = [t for t in tasks if t not in PLAN_CASES]
    if unknown:
        raise ValueError(f"unknown tasks {unknown}; known: {', '.join(PLAN_CASES)}")
    use_own_domain()
    run_dir.mkdir(parents=True, exist_ok=True)
    provenance = run_record(data={"run_dir": run_dir}, seed=seed)
    cell = CellGeometry()
    graph = _Graph()
    context = driver_context()
    client = None
    steps: list[dict] = []
    try:
        graph.start("sim_bridge", {"real_time_factor": SIM_PACE,
                                   "camera_rate": SIM_CAMERA_RATE}, run_dir)
        graph.start("dynamics_server", {"backend": backend}, run_dir)
        client = _Client(context)
        for name, ready in (("/sim/reset_scene", client.reset.service_is_ready),
                            ("/sqpd/predict_push", client.predict.service_is_ready)):
            if not client.spin_until(lambda r=ready: r() or bool(graph.dead()), 120.0) \
                    or graph.dead():
                raise RuntimeError(f"{name} did not come up within 120 s (exited: "
                                   f"{graph.dead()}); logs in {run_dir}")
        with tqdm(total=len(tasks) * (scenes + 1), desc="plan bench", unit="step") as bar:
            for task_name in tasks:
                k, h = PLAN_CASES[task_name]
                trials = TrialConfig(task=task_name, trials=scenes, seed=seed, num_samples=k,
                                     run_dir=run_dir)
                grasp = (GraspPlanner(GraspConfig()) if TASK_KINDS[task_name] in GRASP_TASKS
                         else None)
                rng = np.random.default_rng(seed)
                for scene in range(-1, scenes):  # scene -1: the uncounted warm-up step
                    scene_seed, object_set, truth, poses = _reset(client, trials, max(scene, 0),
                                                                  cell, grasp)
                    objects = ObjectSet(poses, truth.sizes, truth.e1, truth.e2, cell.table_z)
                    step = _step(client, objects, truth.task, grasp, k, h, cell, rng)
                    if scene >= 0:
                        steps.append({"task": task_name, "scene": scene, "seed": scene_seed,
                                      "object_set": object_set, **step})
                    bar.update()
                    if graph.dead():
                        raise RuntimeError(f"nodes exited during the bench: {graph.dead()}; "
                                           f"logs in {run_dir}")
    finally:
        if client is not None:
            client.destroy()
        rclpy.try_shutdown(context=context)
        graph.stop()
    return summarize_plan_bench(steps, scenes, seed, backend, provenance)


def summarize_plan_bench(steps: list[dict], scenes: int, seed: int, backend: str,
                         provenance: dict) -> dict:
    """The report of :func:`run_plan_bench` from its per-step records."""
    tasks = {}
    for task_name in dict.fromkeys(s["task"] for s in steps):
        mine = [s for s in steps if s["task"] == task_name]
        k, h = PLAN_CASES[task_name]
        tasks[task_name] = {
            "K": k, "H": h, "objects": TrialConfig(task=task_name).objects,
            **{part: _stats([s[part] for s in mine]) for part in PARTS},
            "sequences_p50": float(np.median([s["sequences"] for s in mine])),
            "candidates_p50": float(np.median([s["candidates"] for s in mine]))}
    return {"tasks": tasks, "steps": steps,
            "config": {"scenes": scenes, "seed": seed, "sim_pace": SIM_PACE, "backend": backend,
                       "dynamics_server": "the node's defaults but backend"},
            "provenance": provenance}


def plan_table(report: dict) -> str:
    """The report of :func:`run_plan_bench` as a Markdown table (p50 [ms] per part)."""
    lines = ["| task | K | H | plan p50 | p90 | prediction | collision | grasp | other |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, t in report["tasks"].items():
        lines.append(f"| {name} | {t['K']} | {t['H']} | {t['plan_ms']['p50']:.0f} | "
                     f"{t['plan_ms']['p90']:.0f} | {t['prediction_ms']['p50']:.0f} | "
                     f"{t['collision_ms']['p50']:.0f} | {t['grasp_ms']['p50']:.0f} | "
                     f"{t['other_ms']['p50']:.0f} |")
    return "\n".join(lines)
