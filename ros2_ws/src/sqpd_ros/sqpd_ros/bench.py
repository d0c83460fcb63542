"""``sqpd bench``: latency of ``/sqpd/predict_push`` over Fast DDS next to the in-process call.

For each inference setting (by default the node's defaults, then float32 on 1 thread for
comparison) it starts ``dynamics_server`` as its own process (the installed executable), builds
a 4-object scene and K·H candidate pushes with the D.1 sampler, then times round trips from a
client node and the same request handled in-process (parse + rollout + flattening, no
transport). The report names each setting as asked and as resolved (the precision 'auto' chose,
the thread count 0 gave).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time
from dataclasses import asdict, dataclass

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor

from sqpd_core.cell import CellGeometry
from sqpd_core.data.objects import ShapeClass
from sqpd_core.dynamics import create_backend, flat_poses, parse_request, rollout
from sqpd_core.dynamics.checkpoints import shipped_checkpoint
from sqpd_core.dynamics.registry import is_learned, torch_threads
from sqpd_core.geometry import pose_to_pos_quat, se2_pose
from sqpd_core.planning.push_sampler import PushSamplerConfig, push_candidates
from sqpd_core.provenance import run_record
from sqpd_interfaces.srv import PredictPush
from sqpd_ros.client import call_service
from sqpd_ros.conversions import superquadric_arrays, superquadric_msg

TABLE_Z = CellGeometry.table_z  # the benchmark scene sits on the default cell's table
CASES = {"K300_H1_N4": (300, 1, 4), "K500_H3_N4": (500, 3, 4)}


@dataclass(frozen=True)
class BenchSettings:
    """One inference setting of a learned backend (the dynamics_server parameters)."""

    precision: str = "auto"  # PRECISIONS
    num_threads: int = 0  # torch threads; 0 = every usable CPU
    device: str = "cpu"  # DEVICES

    @property
    def label(self) -> str:
        return f"{self.precision}_{self.num_threads}thr_{self.device}"


#: The node's defaults, then the float32 single-thread reference.
DEFAULT_SETTINGS = (BenchSettings(), BenchSettings("float32", 1, "cpu"))


@dataclass(frozen=True)
class BenchConfig:
    """What to benchmark."""

    backend: str = "sqpdnet"
    checkpoint: str = ""  # '' = shipped
    settings: tuple[BenchSettings, ...] = DEFAULT_SETTINGS  # learned backends only
    calls: int = 100  # timed calls per case
    warmup: int = 10


def _scene(n: int, k: int, h: int, seed: int) -> tuple[list, np.ndarray]:
    """N boxes/cylinders on the table and K*H absolute push rows (x y z yaw) aimed at them."""
    rng = np.random.default_rng(seed)
    poses = np.stack([se2_pose(0.33 + 0.07 * i, rng.uniform(-0.1, 0.1), rng.uniform(-3, 3))
                      for i in range(n)])
    sizes = np.tile([0.025, 0.035, 0.03], (n, 1))
    poses[:, 2, 3] = TABLE_Z + sizes[:, 2]
    shape = np.array([ShapeClass.BOX, ShapeClass.CYLINDER] * n)[:n]
    sizes[shape == ShapeClass.CYLINDER, 1] = sizes[shape == ShapeClass.CYLINDER, 0]
    exps = {ShapeClass.BOX: (0.2, 0.2), ShapeClass.CYLINDER: (0.2, 1.0)}
    pos, quat = pose_to_pos_quat(poses)
    objects = [superquadric_msg(i, pos[i], quat[i], sizes[i], *exps[ShapeClass(shape[i])])
               for i in range(n)]
    cands = push_candidates(poses, sizes, shape, TABLE_Z, PushSamplerConfig())
    pick = rng.integers(len(cands), size=k * h)
    rows = np.column_stack([cands.start[pick], cands.yaw[pick]])
    return objects, rows.reshape(-1)


def _percentiles(times_s: list[float]) -> tuple[float, float]:
    ms = np.asarray(times_s) * 1e3
    return float(np.percentile(ms, 50)), float(np.percentile(ms, 99))


def run_bench(config: BenchConfig) -> dict:
    """Measure every case under every setting (one setting for a backend that is not learned).

    Returns:
        ``{"runs": [{"settings": {"precision", "num_threads", "device", "resolved_precision",
        "resolved_threads"}, "predict_push": {case: {...}}}, ...], "predict_push": the first
        run's cases, "config": {...}, ...}``.
    """
    checkpoint = config.checkpoint
    learned = is_learned(config.backend)
    if learned and not checkpoint:
        checkpoint = str(shipped_checkpoint(config.backend))
    runs = [_run_setting(config, checkpoint, settings)
            for settings in (config.settings if learned else (None,))]
    return {"runs": runs, "predict_push": runs[0]["predict_push"],
            "config": {"backend": config.backend, "checkpoint": checkpoint,
                       "calls": config.calls, "warmup": config.warmup,
                       "cpu_count": os.cpu_count()},
            "scene_seeds": {name: k + h for name, (k, h, _) in CASES.items()},
            "provenance": run_record(data={}, seed=None,
                                     checkpoints={config.backend: checkpoint} if learned else {})}


def _run_setting(config: BenchConfig, checkpoint: str, settings: BenchSettings | None) -> dict:
    """Every case with one server started under ``settings`` (None: not a learned backend)."""
    executable = shutil.which("dynamics_server")
    if executable is None:
        raise RuntimeError("dynamics_server is not on PATH: `source env.sh` after `make setup`")
    argv = [executable, "--ros-args", "-p", f"backend:={config.backend}",
            "-p", f"table_z:={TABLE_Z}"]
    options: dict = {}
    if settings is not None:
        options = {"checkpoint": checkpoint, "precision": settings.precision,
                   "num_threads": settings.num_threads, "device": settings.device}
        argv += [arg for name, value in options.items() for arg in ("-p", f"{name}:={value}")]
    model = create_backend(config.backend, **options)  # before the server: a bad setting fails
    server = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT,
                              start_new_session=True)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node(f"sqpd_bench_{os.getpid()}", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    results = {}
    try:
        client = node.create_client(PredictPush, "/sqpd/predict_push")
        deadline = time.monotonic() + 60.0
        while not client.service_is_ready():
            if time.monotonic() > deadline or server.poll() is not None:
                raise RuntimeError("dynamics_server did not come up within 60 s")
            executor.spin_once(timeout_sec=0.1)
        for name, (k, h, n) in CASES.items():
            objects, actions = _scene(n, k, h, seed=k + h)
            request = PredictPush.Request(objects=objects, action_frame=0, horizon=h,
                                          actions=actions)
            service_s, compute_ms = [], []
            for i in range(config.warmup + config.calls):
                t0 = time.perf_counter()
                response = call_service(client, request,
                                        lambda t: executor.spin_once(timeout_sec=t),
                                        timeout=60.0, resend_after=10.0)
                if not response.success:
                    raise RuntimeError(f"{name}: {response.message}")
                if i >= config.warmup:
                    service_s.append(time.perf_counter() - t0)
                    compute_ms.append(response.compute_time_ms)
            arrays = superquadric_arrays(objects)
            inprocess_s = []
            for i in range(config.warmup + config.calls):
                t0 = time.perf_counter()
                parsed = parse_request(arrays["positions"], arrays["quaternions"],
                                       arrays["sizes"], arrays["e1"], arrays["e2"], 0, h,
                                       actions, table_z=TABLE_Z, max_objects=16,
                                       max_rows=100000)
                flat_poses(rollout(model, parsed))
                if i >= config.warmup:
                    inprocess_s.append(time.perf_counter() - t0)
            s50, s99 = _percentiles(service_s)
            i50, i99 = _percentiles(inprocess_s)
            results[name] = {"service_p50_ms": s50, "service_p99_ms": s99,
                             "inprocess_p50_ms": i50, "inprocess_p99_ms": i99,
                             "server_compute_p50_ms": float(np.median(compute_ms)),
                             "calls": config.calls}
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
        os.killpg(server.pid, signal.SIGINT)
        server.wait(10)
    described: dict = {}
    if settings is not None:
        described = {**asdict(settings), "resolved_precision": getattr(model, "precision", None),
                     "resolved_threads": torch_threads()}
    return {"settings": described, "predict_push": results}


def report_table(report: dict) -> str:
    """A report of :func:`run_bench` as a Markdown table (one row per setting and case)."""
    lines = ["| setting | case | service p50 / p99 [ms] | in-process p50 / p99 [ms] |",
             "|---|---|---|---|"]
    for run in report["runs"]:
        s = run["settings"]
        label = (f"{s['precision']} -> {s['resolved_precision']}, {s['num_threads']} -> "
                 f"{s['resolved_threads']} threads, {s['device']}" if s else report["config"]
                 ["backend"])
        for case, r in run["predict_push"].items():
            lines.append(f"| {label} | {case} | {r['service_p50_ms']:.1f} / "
                         f"{r['service_p99_ms']:.1f} | {r['inprocess_p50_ms']:.1f} / "
                         f"{r['inprocess_p99_ms']:.1f} |")
    return "\n".join(lines)
