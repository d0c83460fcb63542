"""``sqpd demo``: the whole cell on the simulated Franka runs one task, step by step, and writes a
report; what ``make demo`` runs.

The graph: sim_bridge, cloud_preprocessor, segmentation, recognition, dynamics_server,
push_executor, mpc_planner and live_view, as the single-process ``cell`` executable (default)
or, with ``--processes``, each node as its own process; every node on sim time (``/clock``)
with the shipped ``sqpd_params.yaml`` plus the demo's few overrides (written to
``<out>/params.yaml``). Node logs go to ``<out>/logs``; the terminal shows one line per MPC step
and the result.

The trial itself is ``sqpd task``'s (:mod:`sqpd_ros.task_trials`): a seeded scene, one RunTask
goal, success judged on the simulator's ground truth. The demo listens beside it to
``/sqpd/objects``, ``/sqpd/segmented_cloud`` and the goal's feedback topic to draw each step.

Report in ``<out>``: ``step_NN.png`` (top view: the segmented cloud, the objects planned on, the
chosen push, predicted vs observed vs true result), ``summary.json``, ``index.html`` (all of it
on one page), ``live_view.png`` (with ``--screenshot``: headless chromium's view of the live
viewer during the run).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections import deque
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import rclpy
import yaml
from rclpy.qos import QoSProfile
from sensor_msgs.msg import PointCloud2

from sqpd_core.cell import CellGeometry
from sqpd_core.dynamics.features import shape_class_from_exponents
from sqpd_core.dynamics.interface import ObjectSet
from sqpd_core.geometry import pose_from_pos_quat
from sqpd_core.planning.costs import GRASP_TASKS
from sqpd_core.planning.grasp import GraspConfig, GraspPlanner
from sqpd_core.planning.report import StepView, plot_step, write_report_page
from sqpd_core.provenance import run_record, utc_now, write_json_atomic
from sqpd_interfaces.action import RunTask
from sqpd_interfaces.msg import SuperquadricArray
from sqpd_ros.cell import DEFAULT_NODES
from sqpd_ros.conversions import InputError, decode_base_cloud, superquadric_arrays
from sqpd_ros.live_view import FEEDBACK_TOPIC, viewer_url
from sqpd_ros.runner import driver_context, use_own_domain
from sqpd_ros.segmentation_node import CLOUD_QOS
from sqpd_ros.task_goal import TASK_KINDS
from sqpd_ros.task_trials import (
    STEP_TIMES,
    TrialConfig,
    _Client,
    _Graph,
    _pose_array,
    _trial,
    _wait_graph,
)

#: Exit status of a demo whose task failed (the run itself worked).
EXIT_TASK_FAILED = 3
#: How long a screenshot may take beyond its wait: starting chromium, loading the viewer [s].
SCREENSHOT_MARGIN_S = 90.0
#: Scene clouds and object lists kept to match a step's observation to its cloud.
HISTORY = 64


@dataclass(frozen=True)
class DemoConfig:
    """What ``sqpd demo`` runs."""

    task: str = "singulation"  # RunTask task name
    seed: int = 0
    planner: str = "sqpdnet"  # sqpdnet | mlp | pybullet | random
    object_set: str = "known"
    num_objects: int = 0  # 0 = the task's default (sqpd task's)
    max_steps: int = 10
    num_samples: int = 100
    processes: bool = False  # one process per node instead of the single-process cell
    live_view: bool = True
    screenshot: bool = False  # a headless browser's shot of the live view after the first push
    screenshot_wait: float = 30.0  # [s, wall] the browser lets the viewer load and draw
    web_port: int = 9090
    grpc_port: int = 9876
    camera_rate: float = 2.0  # /points2 [Hz, sim time]
    out: Path = Path("reports/demo")
    graph_timeout: float = 180.0  # [s, wall] for the graph to come up

    def __post_init__(self) -> None:
        if self.task not in TASK_KINDS:
            raise ValueError(f"task {self.task!r} unknown; one of {', '.join(TASK_KINDS)}")
        if self.screenshot and not self.live_view:
            raise ValueError("--screenshot needs the live view (drop --no-live-view)")

    def trial_config(self) -> TrialConfig:
        return TrialConfig(task=self.task, trials=1, seed=self.seed, planner=self.planner,
                           num_objects=self.num_objects, max_steps=self.max_steps,
                           num_samples=self.num_samples, object_sets=(self.object_set,),
                           camera_rate=self.camera_rate, run_dir=self.out / "logs",
                           graph_timeout=self.graph_timeout)


def shipped_params_file() -> Path:
    """``sqpd_params.yaml`` as installed in ``sqpd_bringup``'s share directory."""
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        path = Path(prefix) / "share" / "sqpd_bringup" / "config" / "sqpd_params.yaml"
        if prefix and path.is_file():
            return path
    raise RuntimeError("sqpd_bringup's sqpd_params.yaml is not installed: run `make setup` and "
                       "`source env.sh`")


def node_names(config: DemoConfig) -> list[str]:
    """The nodes of the demo, in start order (no dynamics_server for the random planner)."""
    names = [n for n in DEFAULT_NODES if not (n == "dynamics_server" and
                                                config.planner == "random")]
    return names + (["live_view"] if config.live_view else [])


def demo_parameters(config: DemoConfig, trial: TrialConfig) -> dict:
    """The shipped parameter file with the demo's overrides, every node on sim time."""
    params = yaml.safe_load(shipped_params_file().read_text())
    overrides = {
        "sim_bridge": {"object_set": config.object_set, "num_objects": trial.objects,
                       "seed": config.seed, "real_time_factor": 0.0,
                       "camera_rate": config.camera_rate},
        "dynamics_server": {"backend": config.planner, "num_threads": 1},
        "mpc_planner": {"planner": "random" if config.planner == "random" else "model",
                        "seed": config.seed, "max_steps": config.max_steps,
                        "num_samples": config.num_samples},
        "live_view": {"web_port": config.web_port, "grpc_port": config.grpc_port},
    }
    chosen = {}
    for name in node_names(config):
        section = dict(params[name]["ros__parameters"])
        section.update(overrides.get(name, {}))
        section["use_sim_time"] = True
        chosen[name] = {"ros__parameters": section}
    return chosen


def _start(config: DemoConfig, params_file: Path, logs: Path) -> _Graph:
    graph = _Graph()
    names = node_names(config)
    ros_args = ["--ros-args", "--params-file", str(params_file)]
    if config.processes:
        commands = {name: [name, *ros_args] for name in names}
    else:
        flags = [a for n in DEFAULT_NODES if n not in names for a in ("--without", n)]
        commands = {"cell": ["cell", *flags, *(["--live-view"] if config.live_view else []),
                             *ros_args]}
    logs.mkdir(parents=True, exist_ok=True)
    for name, argv in commands.items():
        log = (logs / f"{name}.log").open("w")
        graph.processes[name] = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                                                 start_new_session=True)
    return graph


class _Recorder:
    """Beside the trial: each step's cloud, observation, push, prediction and true result."""

    def __init__(self, client: _Client, config: DemoConfig, url: str, t0: float) -> None:
        self._client = client
        self._config = config
        self._url = url
        self._t0 = t0
        self.steps: list[dict] = []
        self.first_push_s: float | None = None
        self.screenshot: subprocess.Popen | None = None
        self._objects: deque[SuperquadricArray] = deque(maxlen=HISTORY)
        self._clouds: deque[PointCloud2] = deque(maxlen=HISTORY)
        node = client.node
        node.create_subscription(SuperquadricArray, "/sqpd/objects",
                                 lambda m: self._objects.append(m),
                                 QoSProfile(depth=10))
        node.create_subscription(PointCloud2, "/sqpd/segmented_cloud",
                                 lambda m: self._clouds.append(m),
                                 CLOUD_QOS)
        node.create_subscription(RunTask.Impl.FeedbackMessage, FEEDBACK_TOPIC,
                                 self._on_feedback, QoSProfile(depth=10))

    def _cloud_of(self, observed) -> tuple[np.ndarray, np.ndarray]:
        """The segmented cloud the observation ``observed`` was recognised from (same stamp)."""
        key = [(o.id, o.pose.position.x, o.pose.position.y) for o in observed]
        stamp = next((m.header.stamp for m in reversed(self._objects)
                      if [(o.id, o.pose.position.x, o.pose.position.y)
                          for o in m.objects] == key), None)
        cloud = next((c for c in reversed(self._clouds) if stamp is not None
                      and c.header.stamp == stamp), None)
        if cloud is None:
            return np.zeros((0, 3), np.float32), np.zeros(0, np.uint32)
        try:
            return decode_base_cloud(cloud, cloud.header.frame_id, 1 << 20, label=True)
        except InputError:
            return np.zeros((0, 3), np.float32), np.zeros(0, np.uint32)

    def _on_feedback(self, msg) -> None:
        fb = msg.feedback
        elapsed = time.monotonic() - self._t0
        if self.first_push_s is None:  # the push began its execution time before this
            self.first_push_s = elapsed - fb.execution_ms / 1000
            print(f"first push started {self.first_push_s:.0f} s after sqpd demo started",
                  flush=True)
            if self._config.screenshot:
                self.screenshot = subprocess.Popen(
                    [sys.executable, "-m", "sqpd_ros.browser", self._url,
                     str(self._config.out / "live_view.png"),
                     "--wait", str(self._config.screenshot_wait)],
                    stdout=subprocess.DEVNULL, stderr=(self._config.out / "logs" /
                                                       "browser.log").open("w"))
        push = fb.chosen_push
        cloud, labels = self._cloud_of(fb.observed_objects)
        truth = self._client.truth[-1] if self._client.truth else None
        times = {name: float(getattr(fb, name)) for name in STEP_TIMES}
        line = (f"step {fb.step}: push from ({push.start.x:.3f}, {push.start.y:.3f}) m toward "
                f"{np.degrees(push.yaw):.0f} deg, {len(fb.observed_objects)} objects seen, cost "
                f"{fb.best_cost:.4f}; plan {times['plan_ms']:.0f} ms, push "
                f"{times['execution_ms'] / 1000:.1f} s; {elapsed:.0f} s since start")
        print(line, flush=True)
        self.steps.append({"line": line, "step": int(fb.step), "cost": float(fb.best_cost),
                           "push": push, "observed": list(fb.observed_objects),
                           "predicted": list(fb.predicted_objects), "cloud": cloud,
                           "labels": labels, "truth": None if truth is None
                           else _pose_array(truth), "times_ms": times, "elapsed_s": elapsed})


def _object_set(objects, table_z: float) -> ObjectSet:
    a = superquadric_arrays(objects)
    return ObjectSet(pose_from_pos_quat(a["positions"], a["quaternions"]), a["sizes"],
                     a["e1"], a["e2"], table_z)


def _write_report(config: DemoConfig, record: dict, steps: list[dict], summary: dict) -> Path:
    cell = CellGeometry()
    true = record["true_objects"]
    true_sizes = np.array([o["size"] for o in true], dtype=np.float64).reshape(-1, 3)
    true_e = np.array([o["e"] for o in true], dtype=np.float64).reshape(-1, 2)
    true_classes = shape_class_from_exponents(true_e[:, 0], true_e[:, 1])
    pngs = []
    for i, step in enumerate(steps):
        after = steps[i + 1]["observed"] if i + 1 < len(steps) else None
        predicted = (_object_set(step["predicted"], cell.table_z).poses
                     if step["predicted"] else None)
        view = StepView(
            step=step["step"], cloud=step["cloud"], labels=step["labels"],
            observed=_object_set(step["observed"], cell.table_z), predicted=predicted,
            observed_after=_object_set(after, cell.table_z) if after else None,
            truth_after=step["truth"], true_sizes=true_sizes, true_classes=true_classes,
            push_start=np.array([step["push"].start.x, step["push"].start.y,
                                 step["push"].start.z]),
            push_yaw=float(step["push"].yaw),
            push_distance=float(step["push"].distance or cell.push_distance),
            cost=step["cost"], times_ms=step["times_ms"])
        pngs.append(plot_step(view, config.out / f"step_{i:02d}.png",
                              f"{config.task}, step {step['step']}: cost {step['cost']:.4f}",
                              cell))
    shot = config.out / "live_view.png"
    return write_report_page(config.out / "index.html", summary, pngs,
                             shot if shot.is_file() else None)


def run_demo(config: DemoConfig) -> int:
    """Bring the cell up, run the task once, report, bring it down; the exit status."""
    t0 = time.monotonic()
    use_own_domain()
    trial = config.trial_config()
    config.out.mkdir(parents=True, exist_ok=True)
    params_file = config.out / "params.yaml"
    params_file.write_text(yaml.safe_dump(demo_parameters(config, trial), sort_keys=False))
    url = viewer_url(config.web_port, config.grpc_port)
    mode = "one process per node" if config.processes else "the single-process cell"
    print(f"sqpd demo: {config.task} with the {config.planner} planner, {trial.objects} "
          f"{config.object_set} objects, seed {config.seed}; {mode}, node logs in "
          f"{config.out / 'logs'}", flush=True)
    graph = _start(config, params_file, trial.run_dir)
    cell = CellGeometry()
    grasp = GraspPlanner(GraspConfig()) if TASK_KINDS[config.task] in GRASP_TASKS else None
    context = driver_context()
    client = None
    try:
        client = _Client(context)
        recorder = _Recorder(client, config, url, t0)
        _wait_graph(client, trial, graph)
        up_s = time.monotonic() - t0
        print(f"graph up after {up_s:.0f} s"
              + (f"; live view: {url}" if config.live_view else ""), flush=True)
        record = _trial(client, trial, 0, cell, grasp)
        client.spin_until(lambda: False, 0.5)  # a trailing feedback message
        if recorder.screenshot is not None:  # the live view stays up until the shot is taken
            client.spin_until(lambda: recorder.screenshot.poll() is not None,
                              config.screenshot_wait + SCREENSHOT_MARGIN_S)
    finally:
        if client is not None:
            client.destroy()
        rclpy.try_shutdown(context=context)
        graph.stop()
    exits = {name: p.returncode for name, p in graph.processes.items()}
    if recorder.screenshot is not None and recorder.screenshot.poll() is None:
        recorder.screenshot.kill()
        print(f"warning: no live view screenshot within {config.screenshot_wait:.0f} + "
              f"{SCREENSHOT_MARGIN_S:.0f} s", flush=True)
    wall_s = time.monotonic() - t0
    verdict = "SUCCESS" if record["success"] else f"FAILURE ({record['failure']})"
    result_line = (f"{config.task}: {verdict} after {record['steps']} pushes, "
                   f"{wall_s:.0f} s wall (judged on the simulator's ground truth)")
    summary = {
        "result_line": result_line, "task": config.task, "planner": config.planner,
        "seed": record["seed"], "object_set": config.object_set, "success": record["success"],
        "failure": record["failure"], "reason": record["reason"], "message": record["message"],
        "steps": record["steps"], "graph_up_s": up_s, "time_to_first_push_s":
        recorder.first_push_s, "wall_s": wall_s, "trial_wall_s": record["wall_s"],
        "real_time_factor": record["real_time_factor"], "node_exit_codes": exits,
        "mode": mode, "config": {k: str(v) if isinstance(v, Path) else v
                                 for k, v in asdict(config).items()},
        "finished": utc_now(), "provenance": run_record(data={}, seed=config.seed),
        "trial_record": record,
        "steps_detail": [{"line": s["line"], "elapsed_s": s["elapsed_s"],
                          "times_ms": s["times_ms"]} for s in recorder.steps],
    }
    write_json_atomic(config.out / "summary.json", summary)
    page = _write_report(config, record, recorder.steps, summary)
    if any(code != 0 for code in exits.values()):
        print(f"warning: node exit codes {exits} (logs in {trial.run_dir})", flush=True)
    print(f"report: {page}", flush=True)
    print(result_line, flush=True)
    return 0 if record["success"] else EXIT_TASK_FAILED
