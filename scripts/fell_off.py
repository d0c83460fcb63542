"""Which objects left the table in closed-loop task runs, and the push that tipped them.

Reads ``sqpd task ... --json`` files only (no simulation): an object whose final true centre lies
below the table top is off the table (on the ground, or on the robot's mount). For each such
object it prints its shape and posture at the start, the push after which its true centre first
sank more than ``--tip`` below its start height (tipped) and below the table top (gone), and at
the tipping push which object the push aimed at (the one whose centre lies nearest the push line
ahead of the push point: the lost object itself or another) and how far the lost object moved.
True poses after each push are the trial records' ``true_xyz_after``.

    python scripts/fell_off.py docs/results/task_*_sqpdnet.json
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from sqpd_core.cell import CellGeometry
from sqpd_core.data.objects import ShapeClass, shape_class_from_exponents


def _first(values: list[float], below: float) -> int | None:
    """Index of the first value below ``below``, or None."""
    return next((i for i, v in enumerate(values) if v < below), None)


def _describe(obj: dict[str, Any]) -> str:
    """One true object of a trial record: posture, shape class, half-extents [m]."""
    shape = ShapeClass(int(shape_class_from_exponents(*obj["e"]))).name.lower()
    posture = "standing" if abs(obj["up"][2]) > 0.9 else "lying"
    half = ", ".join(f"{v:.3f}" for v in obj["size"])
    return f"{posture} {shape} (half-extents {half} m)"


def _aim(push: list[float], centres: np.ndarray) -> int:
    """The object a push (x, y, z [m], yaw [rad]) aims at: nearest its line, ahead of it."""
    x, y, _, yaw = push
    u = np.array([math.cos(yaw), math.sin(yaw)])
    offset = centres[:, :2] - np.array([x, y])
    across = np.abs(offset @ np.array([-u[1], u[0]]))
    return int(np.argmin(np.where(offset @ u > 0, across, np.inf)))


def report(path: Path, tip: float, table_z: float) -> list[str]:
    """The lines for one task JSON: a total, then one per object off the table."""
    run = json.loads(path.read_text())
    lines = []
    trials = 0
    for record in run["trial_records"]:
        lost = [i for i, pose in enumerate(record["final_true_poses"]) if pose[2][3] < table_z]
        trials += bool(lost)
        pushes = [s["push"] for s in record["step_records"]]
        # (steps + 1, N, 3) true centres [m]: at the start, then after each executed push
        track = np.array([[o["xyz"] for o in record["true_objects"]]]
                         + [s["true_xyz_after"] for s in record["step_records"]])
        for i in lost:
            heights = list(track[1:, i, 2])
            tipped = _first(heights, track[0, i, 2] - tip)
            gone = _first(heights, table_z)
            line = (f"  trial {record['trial']} ({record['failure'] or 'success'}): "
                    f"{_describe(record['true_objects'][i])}: tipped after push {tipped}, "
                    f"gone {'after the last push' if gone is None else f'after push {gone}'}")
            if tipped is not None:
                aim = _aim(pushes[tipped], track[tipped])
                moved = np.linalg.norm(track[tipped + 1, i, :2] - track[tipped, i, :2])
                line += (f"; that push (height {100 * (pushes[tipped][2] - table_z):.1f} cm) "
                         f"aimed at {'it' if aim == i else f'object {aim}'}, it moved "
                         f"{100 * moved:.1f} cm")
            lines.append(line)
    commit = run["provenance"]["git_commit"][:7]
    return [f"{run['task']} / {run['planner']} ({path.name}, commit {commit}): "
            f"{trials} of {len(run['trial_records'])} trials lost an object", *lines]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="task JSONs of sqpd task --json")
    parser.add_argument("--tip", type=float, default=0.01,
                        help="tipped: the centre this far below its start height [m]")
    parser.add_argument("--table-z", type=float, default=CellGeometry().table_z,
                        help="table top height in the base frame [m]")
    args = parser.parse_args()
    for path in args.runs:
        if not path.is_file():
            parser.error(f"{path}: no such file")
        print("\n".join(report(path, args.tip, args.table_z)))


if __name__ == "__main__":
    main()
