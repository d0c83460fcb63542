"""``sqpd bench``: latency of ``/sqpd/predict_push`` over Fast DDS next to the in-process call.

For each inference setting (by default the node's defaults, then float32 on 1 thread for
comparison) it starts ``dynamics_server`` as its own process (the installed executable), builds
a 4-object scene and K·H candidate pushes with the D.1 sampler, then times round trips from a
client node and the same request handled in-process (parse + rollout + flattening, no
transport). The report names each setting as asked and as resolved (the precision 'auto' chose,
the thread count 0 gave).

Load (``--clients C --duration S``): on the first setting's server, C clients, each a thread with
its own process with its own node, send the K=300, H=1, N=4 request back to back for S seconds;
``--heavy M`` adds M clients that send requests at the server's compute budget meanwhile (N=16,
K*H*N = ``max_work``). Each group reports requests sent, answered, failed (answered with
success=false), lost (no answer within the call timeout, after resends) and resent (answered only
after a resend), and its latency percentiles.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from typing import Any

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
from sqpd_ros.client import ServiceTimeoutError, call_service
from sqpd_ros.conversions import superquadric_arrays, superquadric_msg
from sqpd_ros.dynamics_server import DEFAULT_MAX_WORK

TABLE_Z = CellGeometry.table_z  # the benchmark scene sits on the default cell's table
CASES = {"K300_H1_N4": (300, 1, 4), "K500_H3_N4": (500, 3, 4)}
LOAD_CASE = "K300_H1_N4"  # what the load clients send
HEAVY_OBJECTS = 16  # N of the heavy clients' requests (K = max_work / N, H = 1)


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
class LoadConfig:
    """Concurrent clients against one server (the first setting's)."""

    clients: int = 4  # clients sending LOAD_CASE back to back
    duration: float = 60.0  # [s] how long every client keeps sending
    heavy: int = 0  # more clients sending requests at the compute budget meanwhile
    timeout: float = 60.0  # [s] a call unanswered this long (after resends) counts as lost
    resend_after: float = 10.0  # [s] a call unanswered this long is sent again (sqpd_ros.client)

    def __post_init__(self) -> None:
        if self.clients < 1 or self.heavy < 0:
            raise ValueError(f"clients must be >= 1 and heavy >= 0, got {self.clients}, "
                             f"{self.heavy}")
        if not (self.duration > 0.0 and 0.0 < self.resend_after <= self.timeout):
            raise ValueError(f"need duration > 0 and 0 < resend_after <= timeout [s], got "
                             f"{self.duration}, {self.resend_after}, {self.timeout}")


@dataclass(frozen=True)
class BenchConfig:
    """What to benchmark."""

    backend: str = "sqpdnet"
    checkpoint: str = ""  # '' = shipped
    settings: tuple[BenchSettings, ...] = DEFAULT_SETTINGS  # learned backends only
    calls: int = 100  # timed calls per case; 0 = no latency cases (load only)
    warmup: int = 10
    load: LoadConfig | None = None  # None = no load run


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
    """Measure every case under every setting (one setting for a backend that is not learned;
    only the first with ``calls`` 0), and the load run on the first setting's server if
    ``config.load`` is set.

    Returns:
        ``{"runs": [{"settings": {"precision", "num_threads", "device", "resolved_precision",
        "resolved_threads"}, "predict_push": {case: {...}}}, ...], "predict_push": the first
        run's cases, "load": {...} (with a load run), "config": {...}, ...}``.
    """
    checkpoint = config.checkpoint
    learned = is_learned(config.backend)
    if learned and not checkpoint:
        checkpoint = str(shipped_checkpoint(config.backend))
    settings = config.settings if learned else (None,)
    if not config.calls:  # a load run only: on the first setting's server
        settings = settings[:1]
    runs = [_run_setting(config, checkpoint, s, config.load if i == 0 else None)
            for i, s in enumerate(settings)]
    report = {"runs": runs, "predict_push": runs[0]["predict_push"],
              "config": {"backend": config.backend, "checkpoint": checkpoint,
                         "calls": config.calls, "warmup": config.warmup,
                         "cpu_count": os.cpu_count()},
              "scene_seeds": {name: k + h for name, (k, h, _) in CASES.items()},
              "provenance": run_record(data={}, seed=None,
                                       checkpoints={config.backend: checkpoint} if learned
                                       else {})}
    if config.load is not None:
        report["load"] = runs[0].pop("load")
    return report


class _ClientNode:
    """A client node with its own context and executor (one per thread)."""

    def __init__(self, name: str) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.client = self.node.create_client(PredictPush, "/sqpd/predict_push")

    def wait_ready(self, timeout: float, server: subprocess.Popen | None = None) -> None:
        """Spin until the service is matched; raises RuntimeError after ``timeout`` [s] or
        when ``server`` (if given) has exited."""
        deadline = time.monotonic() + timeout
        while not self.client.service_is_ready():
            if time.monotonic() > deadline or (server is not None and server.poll() is not None):
                raise RuntimeError(f"dynamics_server did not come up within {timeout} s")
            self.executor.spin_once(timeout_sec=0.1)

    def call(self, request: PredictPush.Request, timeout: float,
             resend_after: float = 10.0) -> PredictPush.Response:
        return call_service(self.client, request,
                            lambda t: self.executor.spin_once(timeout_sec=t), timeout=timeout,
                            resend_after=resend_after)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def _start_server(config: BenchConfig, checkpoint: str,
                  settings: BenchSettings | None) -> tuple[subprocess.Popen, object]:
    """The dynamics_server process for ``settings`` (None: not a learned backend) and the same
    backend in this process (made first: a bad setting fails here, not in the server)."""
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
    model = create_backend(config.backend, **options)
    server = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT,
                              start_new_session=True)
    return server, model


def _run_setting(config: BenchConfig, checkpoint: str, settings: BenchSettings | None,
                 load: LoadConfig | None) -> dict:
    """Every case (and the load run, if ``load``) with one server started under ``settings``
    (None: not a learned backend)."""
    server, model = _start_server(config, checkpoint, settings)
    client = _ClientNode(f"sqpd_bench_{os.getpid()}")
    run: dict = {}
    try:
        client.wait_ready(60.0, server)
        run["predict_push"] = {name: _time_case(config, client, model, *shape)
                               for name, shape in CASES.items()} if config.calls else {}
        if load is not None:
            run["load"] = run_load(load)
    finally:
        client.close()
        os.killpg(server.pid, signal.SIGINT)
        server.wait(10)
    described: dict = {}
    if settings is not None:
        described = {**asdict(settings), "resolved_precision": getattr(model, "precision", None),
                     "resolved_threads": torch_threads()}
    return {"settings": described, **run}


def _time_case(config: BenchConfig, client: _ClientNode, model, k: int, h: int,
               n: int) -> dict:
    """Service round trips and in-process calls of one case: percentiles [ms]."""
    objects, actions = _scene(n, k, h, seed=k + h)
    request = PredictPush.Request(objects=objects, action_frame=0, horizon=h, actions=actions)
    service_s, compute_ms = [], []
    for i in range(config.warmup + config.calls):
        t0 = time.perf_counter()
        response = client.call(request, timeout=60.0)
        if not response.success:
            raise RuntimeError(f"K={k} H={h} N={n}: {response.message}")
        if i >= config.warmup:
            service_s.append(time.perf_counter() - t0)
            compute_ms.append(response.compute_time_ms)
    arrays = superquadric_arrays(objects)
    inprocess_s = []
    for i in range(config.warmup + config.calls):
        t0 = time.perf_counter()
        parsed = parse_request(arrays["positions"], arrays["quaternions"], arrays["sizes"],
                               arrays["e1"], arrays["e2"], 0, h, actions, table_z=TABLE_Z,
                               max_objects=16, max_rows=100000)
        flat_poses(rollout(model, parsed))
        if i >= config.warmup:
            inprocess_s.append(time.perf_counter() - t0)
    s50, s99 = _percentiles(service_s)
    i50, i99 = _percentiles(inprocess_s)
    return {"service_p50_ms": s50, "service_p99_ms": s99, "inprocess_p50_ms": i50,
            "inprocess_p99_ms": i99, "server_compute_p50_ms": float(np.median(compute_ms)),
            "calls": config.calls}


def _load_client(index: int, shape: tuple[int, int, int], load: LoadConfig,
                 start: Any, results: Any) -> None:
    """One load client, in its own process with its own node (as real clients are; threads of
    one process would share its interpreter lock and skew each other's latencies): one warm-up
    call (not counted; it meets the start-up response drop of :mod:`sqpd_ros.client`), then the
    request of ``shape`` (K, H, N) back to back until the run's end. Puts its tally ``(index,
    {"sent", "answered", "failed", "lost", "resent", "latencies_s", "messages", "error"})`` on
    ``results``."""
    tally: dict = {"sent": 0, "answered": 0, "failed": 0, "lost": 0, "resent": 0,
                   "latencies_s": [], "messages": [], "error": ""}
    client = None
    try:
        k, h, n = shape
        objects, actions = _scene(n, k, h, seed=k + h)
        request = PredictPush.Request(objects=objects, action_frame=0, horizon=h,
                                      actions=actions)
        client = _ClientNode(f"sqpd_bench_load_{os.getpid()}_{index}")
        client.wait_ready(60.0)
        client.call(request, timeout=load.timeout)
        start.wait(load.timeout + 120.0)
        end = time.monotonic() + load.duration
        while time.monotonic() < end:
            tally["sent"] += 1
            t0 = time.perf_counter()
            try:
                response = client.call(request, timeout=load.timeout,
                                       resend_after=load.resend_after)
            except ServiceTimeoutError:
                tally["lost"] += 1
                continue
            latency = time.perf_counter() - t0
            tally["latencies_s"].append(latency)
            tally["resent"] += latency >= load.resend_after
            tally["answered"] += 1
            if not response.success:
                tally["failed"] += 1
                tally["messages"] = sorted({*tally["messages"], response.message})
    except Exception as err:  # reported by run_load; the other clients must not wait for it
        tally["error"] = repr(err)
        start.abort()
    finally:
        if client is not None:
            client.close()
        results.put((index, tally))


def _summary(tallies: list[dict], duration: float) -> dict:
    latencies = [t for tally in tallies for t in tally["latencies_s"]]
    p50, p99 = _percentiles(latencies) if latencies else (None, None)
    return {"clients": len(tallies), "duration_s": duration,
            **{key: sum(t[key] for t in tallies)
               for key in ("sent", "answered", "failed", "lost", "resent")},
            "p50_ms": p50, "p99_ms": p99,
            "max_ms": 1e3 * max(latencies) if latencies else None,
            "answered_per_client": [t["answered"] for t in tallies],
            "refusals": sorted({m for t in tallies for m in t["messages"]})}


def run_load(load: LoadConfig) -> dict:
    """Concurrent clients, each its own process, against the running dynamics_server (see the
    module docstring).

    Returns:
        ``{"clients", "duration_s", "sent", "answered", "failed", "lost", "resent" (calls
        answered only after a resend), "p50_ms", "p99_ms", "max_ms", "answered_per_client",
        "refusals", "case", "heavy": {the same keys for the heavy clients, "work"} (only with
        heavy clients)}``.
    """
    heavy_k = DEFAULT_MAX_WORK // HEAVY_OBJECTS
    shapes = [CASES[LOAD_CASE]] * load.clients + [(heavy_k, 1, HEAVY_OBJECTS)] * load.heavy
    context = get_context("spawn")
    start, results = context.Barrier(len(shapes)), context.Queue()
    processes = [context.Process(target=_load_client, args=(i, shape, load, start, results),
                                 daemon=True) for i, shape in enumerate(shapes)]
    for process in processes:
        process.start()
    tallies: dict[int, dict] = {}
    try:
        for _ in processes:
            index, tally = results.get(timeout=load.duration + 3 * load.timeout + 240.0)
            tallies[index] = tally
    finally:
        for process in processes:
            process.join(30.0)
            if process.is_alive():
                process.kill()
    errors = [f"client {i}: {t['error']}" for i, t in sorted(tallies.items()) if t["error"]]
    if errors:
        raise RuntimeError(f"load run failed: {errors}")
    ordered = [tallies[i] for i in range(len(shapes))]
    report = _summary(ordered[:load.clients], load.duration) | {"case": LOAD_CASE}
    if load.heavy:
        report["heavy"] = _summary(ordered[load.clients:], load.duration) | {
            "work": heavy_k * HEAVY_OBJECTS, "case": f"K{heavy_k}_H1_N{HEAVY_OBJECTS}"}
    return report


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
    load = report.get("load")
    if load is not None:
        lines += ["", "| load clients | case | sent | answered | failed | lost | resent | "
                  "p50 / p99 / max [ms] |", "|---|---|---|---|---|---|---|---|"]
        for group in (load, load.get("heavy")):
            if group is not None:
                times = " / ".join("-" if group[k] is None else f"{group[k]:.1f}"
                                   for k in ("p50_ms", "p99_ms", "max_ms"))
                lines.append(f"| {group['clients']} | {group['case']} | {group['sent']} | "
                             f"{group['answered']} | {group['failed']} | {group['lost']} | "
                             f"{group['resent']} | {times} |")
    return "\n".join(lines)
