"""``sqpd generate``: paper-scale push datasets from the simulated cell (appendix D.1).

A dataset directory holds one ``.npz`` per push tuple (:mod:`sqpd_core.data.dataset`), a
``{sequence:06d}.done`` marker per finished sequence, and ``generate.json`` with the arguments.

Determinism: sequence ``s`` draws everything from ``default_rng([seed, set_code, s])`` in a fresh
:class:`SimWorld`, so its tuples do not depend on the number of workers or on which sequences
ran before. Object counts take turns: with counts ``c_0..c_{m-1}``, sequence ``s`` has
``c_{s mod m}`` objects, and each count has its own quota of ``tuples / m`` tuples (the paper's
"300 per object count"); a count's sequences are committed in order until its quota is met (the
last one truncated). Which sequences end up on disk is therefore a function of the arguments
alone. Tuples are written by the main process only, in that order, so an interrupted run resumes
where it stopped (``generate.json`` must match).

Interruption at any moment (``kill -9`` included) loses nothing that was committed: every file is
written with :func:`sqpd_core.provenance.atomic_output` (temporary + rename), and a sequence counts
as done only once its ``.done`` marker exists, which is written after its tuples. On resume the
temporaries of the killed run are deleted and the first unfinished sequence of every object count
is simulated again from its own seed, which rewrites any of its tuples already on disk with the
same bytes.

The cell is the ``domain`` profile's (:mod:`sim_bridge.cell.domains`): its physics, its camera and
its push speed; the default ``train`` is the cell the shipped models were trained on.

Per sequence: drop 1–4 random objects (acceptance rules in :meth:`SimWorld.random_drop`), then
up to ``pushes`` times: capture the labelled cloud at the capture pose, sample a push (up to
``max_tries`` candidates, each rejected and rolled back when a reject rule fires), store the
tuple. A sequence ends early when no candidate succeeds.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, replace
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from tqdm import tqdm

from sim_bridge.cell.domains import DOMAINS, domain
from sim_bridge.cell.world import SimWorld
from sim_bridge.push import PushConfig, execute_push, push_tool_pose
from sqpd_core.data.dataset import PushTuple, save_tuple
from sqpd_core.data.objects import OBJECT_SETS
from sqpd_core.geometry import transform_points
from sqpd_core.perception.preprocess import PreprocessConfig, preprocess_cloud
from sqpd_core.planning.push_sampler import PushSamplerConfig, push_candidates, sample_push
from sqpd_core.provenance import remove_stale_temporaries, write_json_atomic

SET_CODES = {name: i for i, name in enumerate(OBJECT_SETS)}  # part of every sequence's seed

#: The push primitive for data generation: collision-free transits teleported, an approach and
#: retreat 0.22 m above the push point (clears the tallest library object, 0.20 m), and faster
#: vertical moves. The push itself (10 via points) runs at the domain's push speed (train:
#: 0.05 m/s, quasi-static), which replaces this config's.
GENERATION_PUSH = PushConfig(fast_transit=True, approach_height=0.22, retreat_height=0.22,
                             descend_speed=0.3, retreat_speed=0.4, line_step=0.04)
#: Tool positions above the push point [m] whose arm configuration is checked for contact with
#: the objects before a candidate is simulated; ``CONTACT_MARGIN`` [m] counts as contact.
DESCENT_CHECK_HEIGHTS = (0.20, 0.10, 0.05, 0.02, 0.0)
CONTACT_MARGIN = 0.001


@dataclass(frozen=True)
class GenerateConfig:
    """Arguments of one generation run (stored in ``generate.json``)."""

    tuples: int  # total tuples to write
    min_objects: int = 1  # fewest objects per scene
    max_objects: int = 4  # most objects per scene
    object_set: str = "known"  # 'known' or 'unknown' library objects
    seed: int = 0  # base seed of every sequence
    pushes: int = 20  # most pushes per sequence
    max_tries: int = 50  # push candidates tried per push before the sequence ends
    store_cloud: bool = True  # store the labelled 2048-point cloud of each tuple
    domain: str = "train"  # cell profile (sim_bridge.cell.domains): physics, camera, push speed

    def __post_init__(self) -> None:
        if self.tuples < 1:
            raise ValueError(f"tuples must be >= 1, got {self.tuples}")
        if not 1 <= self.min_objects <= self.max_objects <= 9:
            raise ValueError(f"object counts must satisfy 1 <= min <= max <= 9, got "
                             f"{self.min_objects}-{self.max_objects}")
        if self.object_set not in OBJECT_SETS:
            raise ValueError(f"object_set must be one of {OBJECT_SETS}, got {self.object_set!r}")
        if self.domain not in DOMAINS:
            raise ValueError(f"domain must be one of {tuple(DOMAINS)}, got {self.domain!r}")
        if self.pushes < 1 or self.max_tries < 1:
            raise ValueError(f"pushes and max_tries must be >= 1, got {self.pushes}, "
                             f"{self.max_tries}")

    @property
    def counts(self) -> list[int]:
        return list(range(self.min_objects, self.max_objects + 1))

    def quotas(self) -> dict[int, int]:
        """Tuples per object count: an even split, the remainder to the smallest counts."""
        base, extra = divmod(self.tuples, len(self.counts))
        return {c: base + (i < extra) for i, c in enumerate(self.counts)}


def sequence_rng(config: GenerateConfig, sequence: int) -> np.random.Generator:
    """The random source of one sequence; independent of workers and run order."""
    return np.random.default_rng([config.seed, SET_CODES[config.object_set], sequence])


def _capture(world: SimWorld, preprocess: PreprocessConfig,
             rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Render at the current (capture) pose: (2048, 3) float32 base-frame cloud, (2048,) labels."""
    frame = world.render_camera(world.wrist_camera_pose(), rng)
    points = transform_points(frame.camera_pose, frame.points.reshape(-1, 3))
    cloud, labels = preprocess_cloud(points, frame.labels.reshape(-1), preprocess, rng)
    return cloud, labels.astype(np.uint8)


def descent_is_clear(world: SimWorld, start: np.ndarray, yaw: float, config: PushConfig) -> bool:
    """Cheap geometric pre-check of a push's descent: False if the arm would touch an object.

    Teleports the arm through IK solutions along the descent line and queries contacts, so the
    caller must save the world state before and restore it after. Candidates that pass are still
    simulated in full (with the collision check of :func:`execute_push`); this only skips the
    ~0.3 s simulation of descents that are certain to hit an object. An IK failure counts as
    clear: the planner reports it (it also tries the flipped hand).
    """
    robot, client = world.robot, world.client
    q_seed = robot.joint_positions()[:7]
    for dz in DESCENT_CHECK_HEIGHTS:
        q = robot.solve_ik(push_tool_pose(start + np.array([0.0, 0.0, dz]), yaw, config), q_seed)
        if q is None:
            return True
        robot.reset_joints(q, gripper_width=config.gripper_width)  # the push's finger opening
        client.performCollisionDetection()  # refresh the broadphase after the teleport
        q_seed = q
        for body in world.object_ids:
            if client.getClosestPoints(robot.body_id, body, CONTACT_MARGIN):
                return False
    return True


def simulate_sequence(config: GenerateConfig, sequence: int) -> list[PushTuple]:
    """Run one sequence in a fresh world; returns its tuples (possibly none)."""
    rng = sequence_rng(config, sequence)
    num_objects = config.counts[sequence % len(config.counts)]
    profile = domain(config.domain)
    cell, camera = profile.cell, profile.camera
    push_config = replace(GENERATION_PUSH, push_speed=profile.push_speed)
    sampler = PushSamplerConfig(push_distance=push_config.distance)
    preprocess = PreprocessConfig(geometry=cell.geometry)
    out: list[PushTuple] = []
    with SimWorld(cell, camera) as world:
        if not world.random_drop(config.object_set, num_objects, rng):
            return out
        specs = world.object_specs
        names = np.array([s.name for s in specs])
        shape_class = np.array([int(s.shape) for s in specs], dtype=np.uint8)
        sizes = np.stack([s.half_extents for s in specs])
        e1, e2 = (np.array([s.exponents[k] for s in specs]) for k in (0, 1))
        for step in range(config.pushes):
            if config.store_cloud:
                cloud, labels = _capture(world, preprocess, rng)
            else:
                cloud, labels = np.zeros((0, 3), np.float32), np.zeros(0, np.uint8)
            before = world.object_poses()
            candidates = push_candidates(before, sizes, shape_class, cell.geometry.table_z, sampler)
            pushed = None
            for _ in range(config.max_tries):
                index = sample_push(candidates, rng)
                if index < 0:
                    break
                state = world.save_state()
                clear = descent_is_clear(world, candidates.start[index],
                                         float(candidates.yaw[index]), push_config)
                world.restore_state(state)
                if not clear:
                    world.remove_state(state)
                    continue
                result = execute_push(world, candidates.start[index], candidates.yaw[index],
                                      sampler.push_distance, push_config, cell.capture_joints)
                if result.success:
                    world.remove_state(state)
                    pushed = index
                    break
                world.restore_state(state)
                world.remove_state(state)
            if pushed is None:
                break
            out.append(PushTuple(
                names=names, shape_class=shape_class, sizes=sizes, e1=e1, e2=e2,
                poses_before=before, poses_after=world.object_poses(),
                push_start=candidates.start[pushed],
                push_yaw=np.array(candidates.yaw[pushed], dtype=np.float64),
                push_distance=np.array(sampler.push_distance, dtype=np.float64),
                table_z=np.array(cell.geometry.table_z, dtype=np.float64), cloud=cloud,
                cloud_labels=labels, seed=np.array(config.seed, dtype=np.int64),
                sequence=np.array(sequence, dtype=np.int64),
                step=np.array(step, dtype=np.int64)))
    return out


@dataclass
class GenerateReport:
    """What a run did: tuples written now and in total, sequences, wall time [s]."""

    written: int
    total: int
    sequences: int
    wall_time: float


class _Progress:
    """Committed state of a dataset directory: per object count, tuples so far and next index."""

    def __init__(self, out: Path, config: GenerateConfig) -> None:
        self.out = out
        self.config = config
        self.quota = config.quotas()
        self.done = dict.fromkeys(config.counts, 0)
        self.next_j = dict.fromkeys(config.counts, 0)
        m = len(config.counts)
        for marker in sorted(out.glob("*.done")):
            sequence = int(marker.stem)
            count = config.counts[sequence % m]
            if sequence // m != self.next_j[count]:
                raise RuntimeError(f"{out}: markers are not contiguous at sequence {sequence}; "
                                   "the directory was not written by one generation run")
            self.done[count] += json.loads(marker.read_text())["tuples"]
            self.next_j[count] += 1

    def open_counts(self) -> list[int]:
        return [c for c in self.config.counts if self.done[c] < self.quota[c]]

    def sequence_of(self, count: int, j: int) -> int:
        return self.config.counts.index(count) + len(self.config.counts) * j

    def commit(self, count: int, sequence: int, tuples: list[PushTuple]) -> int:
        keep = tuples[: self.quota[count] - self.done[count]]
        for item in keep:
            save_tuple(self.out, item)
        write_json_atomic(self.out / f"{sequence:06d}.done", {"tuples": len(keep)})
        self.done[count] += len(keep)
        self.next_j[count] += 1
        return len(keep)


def _check_or_write_arguments(out: Path, config: GenerateConfig) -> None:
    path = out / "generate.json"
    arguments = asdict(config)
    if path.exists():
        # Runs from before domains existed stored no "domain": they are train-domain runs.
        stored = {"domain": "train", **json.loads(path.read_text())}
        if stored != arguments:
            raise RuntimeError(f"{out} holds a run with other arguments: {stored}; "
                               "use a new --out directory or the same arguments to resume")
    else:
        write_json_atomic(path, arguments)
    remove_stale_temporaries(out)  # what a killed run with these arguments was writing


def _schedule(progress: _Progress, in_flight: dict[int, int],
              window: int) -> Iterator[tuple[int, int, int]]:
    """Next (count, j, sequence) jobs to start, round-robin over counts still below quota."""
    for count in progress.open_counts():
        while in_flight.get(count, 0) < window:
            j = progress.next_j[count] + in_flight.get(count, 0)
            in_flight[count] = in_flight.get(count, 0) + 1
            yield count, j, progress.sequence_of(count, j)


def generate(out: Path, config: GenerateConfig, workers: int = 1,
             progress_bar: bool = True) -> GenerateReport:
    """Generate (or resume generating) a dataset into ``out``; see the module docstring."""
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    out = Path(out)
    _check_or_write_arguments(out, config)
    state = _Progress(out, config)
    start_total = sum(state.done.values())
    bar = tqdm(total=config.tuples, initial=start_total, unit="tuple", disable=not progress_bar,
               desc=f"generate {out.name}")
    t0 = time.perf_counter()
    sequences = 0
    results: dict[int, dict[int, list[PushTuple]]] = {c: {} for c in config.counts}
    in_flight: dict[int, int] = {}
    pending: dict[Future[list[PushTuple]], tuple[int, int]] = {}
    context = get_context("spawn")
    # The workers' PyBullet imports and connects are silenced at the source (sim_bridge.quiet).
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        while state.open_counts() or pending:
            for count, j, sequence in _schedule(state, in_flight, workers):
                pending[pool.submit(simulate_sequence, config, sequence)] = (count, j)
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in finished:
                count, j = pending.pop(future)
                results[count][j] = future.result()
            for count in config.counts:  # commit each count's sequences in order
                while state.next_j[count] in results[count]:
                    j = state.next_j[count]
                    tuples = results[count].pop(j)
                    in_flight[count] -= 1
                    if state.done[count] < state.quota[count]:
                        bar.update(state.commit(count, state.sequence_of(count, j), tuples))
                        sequences += 1
                    else:  # computed speculatively after the quota filled: discard
                        state.next_j[count] += 1
    bar.close()
    total = sum(state.done.values())
    return GenerateReport(written=total - start_total, total=total, sequences=sequences,
                          wall_time=time.perf_counter() - t0)

