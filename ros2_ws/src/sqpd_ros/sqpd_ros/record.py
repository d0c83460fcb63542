"""``sqpd record``: run random pushes through the node graph and record them as a rosbag2 bag.

The graph is ``sqpd task``'s (:mod:`sqpd_ros.task_trials`) with the ``random`` planner: sim_bridge
on the chosen cell profile (``--domain``; its push speed goes to push_executor), the perception
nodes, push_executor and mpc_planner, every node on sim time. Scene after scene
(``/sim/reset_scene``, seeded as ``sqpd task`` seeds its trials, the object sets taking turns;
each object count of ``num_objects`` in turn for one scene of every object set) a RunTask of
``task`` runs with random pushes for at most ``pushes_per_scene`` steps, until ``pushes`` pushes
were executed. The random planner's pushes do not depend on the task; the task decides when a
scene is done early (singulation: the objects stand apart, which a 1-object scene does from the
start; moving: every object at its goal).

The bag (MCAP, :mod:`sqpd_ros.bag_recorder`) holds ``/points2``, ``/depth/camera_info``,
``/joint_states``, ``/sqpd/objects``, ``/sqpd/executed_pushes``, and for evaluation only the
simulator's ``/sim/object_poses`` and each dropped scene's true objects on ``/sim/scene_objects``.
``sqpd dataset from-bag`` turns it into push tuples without reading either /sim topic.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import rclpy
from std_msgs.msg import Header
from tqdm import tqdm

from sqpd_core.cell import CellGeometry
from sqpd_core.geometry import pose_to_pos_quat
from sqpd_core.kinematics import arm_model
from sqpd_core.provenance import run_record, write_json_atomic
from sqpd_interfaces.msg import SuperquadricArray
from sqpd_ros.bag_recorder import SCENE_TRUTH_TOPIC, BagRecorder
from sqpd_ros.conversions import superquadric_msg
from sqpd_ros.runner import driver_context, use_own_domain
from sqpd_ros.task_command import RECORD_TASKS
from sqpd_ros.task_trials import (
    TrialConfig,
    _Client,
    _Graph,
    _reset,
    _run_goal,
    _start_graph,
    _wait_graph,
)

#: The executed-push topic the recording is counted by.
EXECUTED_TOPIC = "/sqpd/executed_pushes"


@dataclass(frozen=True)
class RecordConfig:
    """What ``sqpd record`` runs."""

    pushes: int  # executed pushes to record
    out: Path  # the bag directory (created)
    domain: str = "train"  # the simulated cell's profile (sim_bridge.cell.domains)
    seed: int = 0  # scene seed of the first scene
    num_objects: tuple[int, ...] = (3,)  # objects per scene, each 1..4, in turn (_scene_objects)
    task: str = "singulation"  # the RunTask of every scene: singulation or moving
    pushes_per_scene: int = 5  # most pushes before the next scene is dropped
    camera_rate: float = 1.0  # sim_bridge's /points2 rate [Hz, sim time]: the bag's size

    def __post_init__(self) -> None:
        if self.pushes < 1 or self.pushes_per_scene < 1:
            raise ValueError(f"pushes and pushes_per_scene must be >= 1, got {self.pushes}, "
                             f"{self.pushes_per_scene}")
        if not self.num_objects or not all(1 <= n <= 4 for n in self.num_objects):
            raise ValueError(f"num_objects must be counts in 1..4, got {self.num_objects}")
        if self.task not in RECORD_TASKS:
            raise ValueError(f"task must be one of {RECORD_TASKS}, got {self.task!r}")
        if self.task == "singulation" and 1 in self.num_objects:
            raise ValueError("a 1-object scene is singulated from the start: record it with "
                             "task moving")

    def trials(self, run_dir: Path) -> TrialConfig:
        """The task-trial settings of the graph and its goals."""
        return TrialConfig(task=self.task, trials=1, seed=self.seed, planner="random",
                           num_objects=self.num_objects[0], max_steps=self.pushes_per_scene,
                           camera_rate=self.camera_rate, run_dir=run_dir, domain=self.domain)


def _scene_objects(config: RecordConfig, trials: TrialConfig, scene: int) -> int:
    """Objects of scene ``scene``: the object sets take turns scene by scene (``_reset``), the
    counts of ``num_objects`` round by round of them, so that every count meets every set."""
    return config.num_objects[(scene // len(trials.object_sets)) % len(config.num_objects)]


def _truth_msg(header: Header, poses, sizes, e1, e2) -> SuperquadricArray:
    objects = []
    for i in range(len(sizes)):
        position, quaternion = pose_to_pos_quat(poses[i])
        objects.append(superquadric_msg(i, position, quaternion, sizes[i], e1[i], e2[i]))
    return SuperquadricArray(header=header, objects=objects)


def record(config: RecordConfig, progress: bool = True) -> dict:
    """Record ``config.pushes`` executed pushes into ``config.out``; the run's summary (also
    written as ``<out>/record.json``). Node logs go to ``<out>_logs/``."""
    out = Path(config.out)
    if out.exists():
        raise FileExistsError(f"{out} exists: record into a new directory")
    domain_id = use_own_domain()
    run_dir = out.with_name(out.name + "_logs")
    run_dir.mkdir(parents=True, exist_ok=True)
    trials = config.trials(run_dir)
    provenance = run_record(data={"out": out}, seed=config.seed)
    cell = CellGeometry()
    graph = _Graph()
    context = driver_context()
    client = recorder = None
    scenes = 0
    try:
        _start_graph(trials, graph)
        client = _Client(context)
        recorder = BagRecorder(client.node, out)
        _wait_graph(client, trials, graph)
        bar = tqdm(total=config.pushes, unit="push", desc=f"record {out.name}",
                   disable=not progress)
        while recorder.counts[EXECUTED_TOPIC] < config.pushes:
            left = config.pushes - recorder.counts[EXECUTED_TOPIC]
            scene = replace(trials, max_steps=min(config.pushes_per_scene, left),
                            num_objects=_scene_objects(config, trials, scenes))
            _, _, truth, before = _reset(client, scene, scenes, cell, None)
            header = Header(stamp=client.node.get_clock().now().to_msg(),
                            frame_id=arm_model("panda").base_frame)  # the sim's arm
            recorder.write(SCENE_TRUTH_TOPIC, _truth_msg(header, before, truth.sizes,
                                                         truth.e1, truth.e2))
            _run_goal(client, scene, truth, before)
            client.spin_until(lambda: False, 0.5)  # the last executed push's message
            bar.update(min(recorder.counts[EXECUTED_TOPIC], config.pushes) - bar.n)
            scenes += 1
            if graph.dead():
                raise RuntimeError(f"nodes exited: {graph.dead()}; logs in {run_dir}")
        bar.close()
        recorder.close()
    except BaseException:
        if recorder is not None:
            recorder.abort()
        raise
    finally:
        if client is not None:
            client.destroy()
        rclpy.try_shutdown(context=context)
        graph.stop()
    summary = {"out": str(out), "domain": config.domain, "scenes": scenes,
               "messages": dict(recorder.counts), "ros_domain_id": domain_id,
               "config": {k: str(v) for k, v in vars(config).items()},
               "provenance": provenance}
    write_json_atomic(out / "record.json", summary)
    return summary
