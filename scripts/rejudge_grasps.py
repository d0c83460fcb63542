"""Grasping trials of ``sqpd task ... --json`` files judged again with the executed grasp as
evidence (``sqpd_ros.task_trials``: a grasp that lifted the true target by MIN_LIFT and moved no
other object more than GRASP_UNDISTURBED is a valid grasp of the true state), for runs recorded
before that rule. Reads the JSONs only: the true centres before the grasp are the last push's
``true_xyz_after`` (the dropped scene's where no push was made), after it ``final_true_xy``.

    python scripts/rejudge_grasps.py docs/results/task_grasping_*_sqpdnet*.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from sqpd_ros.task_trials import MIN_LIFT, grasp_proven


def rejudged(record: dict) -> bool:
    """Whether one trial record is a success under the current rule."""
    if record["success"]:
        return True
    if record["reason"] != "done" or record["failure"] == "fell_off":
        return False
    if record["target_lift_m"] is None:
        return False
    steps = record["step_records"]
    before = np.array(steps[-1]["true_xyz_after"] if steps
                      else [o["xyz"] for o in record["true_objects"]])[:, :2]
    proven = grasp_proven(record["target_lift_m"], before, np.array(record["final_true_xy"]),
                          record["true_target"])
    return proven or (bool(record["true_task_holds"]) and record["target_lift_m"] >= MIN_LIFT)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="sqpd task --json files (grasping)")
    args = parser.parse_args()
    for path in args.runs:
        run = json.loads(path.read_text())
        records = run["trial_records"]
        new = [r["trial"] for r in records if rejudged(r) and not r["success"]]
        total = sum(r["success"] for r in records) + len(new)
        print(f"{path.name} ({run['task']} / {run['planner']}, commit "
              f"{run['provenance']['git_commit'][:7]}): {sum(r['success'] for r in records)} / "
              f"{len(records)} as recorded, {total} / {len(records)} with the executed grasp as "
              f"evidence (trials {new})")


if __name__ == "__main__":
    main()
