"""Score the geometric and the learned perception paths on the stored clouds of push tuples.

Each tuple's labelled 2048-point cloud (the data generator's crop and height cut) goes through
the same chain for both paths: the seeded RANSAC table removal (:func:`remove_table`, the table
height taken from the fitted plane under the cloud), the path's segmenter on the kept points,
the path's recogniser on its segments. Points removed with the table count as "no object" in
the mIoU. Scores come from :mod:`sqpd_core.perception.evaluation` (fits matched to the true
objects by xy distance within 5 cm; position, symmetry-aware orientation, size, Chamfer to the
exact box/cylinder surface). Per-stage latency is wall time on this machine.

    python scripts/perception_on_tuples.py --data data/test_unknown --limit 200 \\
        --json docs/results/perception_tuples_test_unknown.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sqpd_core.data.dataset import load_tuple, tuple_paths
from sqpd_core.data.objects import ShapeClass
from sqpd_core.dynamics.checkpoints import ASSETS
from sqpd_core.perception.dgcnn import SHIPPED_SEGMENTATION, LearnedSegmenter, load_segmenter
from sqpd_core.perception.evaluation import ScoreConfig, TrueObject, score_scene, summarise
from sqpd_core.perception.fitting import FitConfig, fit_objects
from sqpd_core.perception.recognition_net import SHIPPED_RECOGNITION, load_recognizer
from sqpd_core.perception.segmentation import GeometricSegmenter, SegmentationConfig
from sqpd_core.perception.table import TableConfig, remove_table
from sqpd_core.provenance import run_record, write_json_atomic

# Where the wrist camera captured the stored clouds (as tests/unit/test_perception_geometric.py).
VIEWPOINT = np.array([0.06, 0.0, 0.962])


def _run_path(name: str, items: list, seed: int) -> dict[str, Any]:
    """Scores and per-stage latency [ms] of one path over the tuples."""
    recognizer = load_recognizer() if name == "learned" else None
    shipped = load_segmenter() if name == "learned" else None
    scores, seg_ms, rec_ms, per_object_ms = [], [], [], []
    for item in items:
        rng = np.random.default_rng(seed)
        kept, table = remove_table(item.cloud, TableConfig(), rng=rng,
                                   height_prior=float(item.table_z))
        table_z = float(table.height_at(kept[:, :2].mean(axis=0, keepdims=True))[0])
        start = time.perf_counter()
        if shipped is not None:
            labels = LearnedSegmenter(shipped.net, table_z, shipped.config).segment(kept)
        else:
            labels = GeometricSegmenter(SegmentationConfig(), VIEWPOINT).segment(kept)
        middle = time.perf_counter()
        if recognizer is not None:
            fits = recognizer.recognise(kept, labels, table_z)
        else:
            fits = fit_objects(kept, labels, table_z, FitConfig(), rng)
        end = time.perf_counter()
        seg_ms.append(1e3 * (middle - start))
        rec_ms.append(1e3 * (end - middle))
        if fits:
            per_object_ms.append(1e3 * (end - middle) / len(fits))
        full = np.zeros(len(item.cloud), dtype=np.int64)
        full[~table.inliers] = labels
        truth = [TrueObject(ShapeClass(int(item.shape_class[i])), item.poses_before[i],
                            item.sizes[i], float(item.e1[i]), float(item.e2[i]))
                 for i in range(item.num_objects)]
        scores.append(score_scene(item.cloud_labels, full, fits, truth, ScoreConfig(), rng))
    summary: dict[str, Any] = summarise(scores)
    summary["latency_ms"] = {
        "segmentation_p50": float(np.median(seg_ms)),
        "recognition_p50": float(np.median(rec_ms)),
        "recognition_per_object_p50": float(np.median(per_object_ms)),
        "chain_p50": float(np.median(np.add(seg_ms, rec_ms))),
    }
    return summary


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, required=True, help="split directory")
    parser.add_argument("--limit", type=int, default=200, help="first N tuples (default 200)")
    parser.add_argument("--paths", default="geometric,learned", help="comma-separated paths")
    parser.add_argument("--seed", type=int, default=0, help="table RANSAC / fit seed")
    parser.add_argument("--json", type=Path, help="write the figures here")
    args = parser.parse_args()
    torch.set_num_threads(1)
    items = [load_tuple(p) for p in tuple_paths(args.data)[:args.limit]]
    report: dict[str, Any] = {"num_tuples": len(items), "paths": {}}
    for name in args.paths.split(","):
        report["paths"][name] = _run_path(name, items, args.seed)
    weights = {"segmentation": ASSETS / SHIPPED_SEGMENTATION,
               "recognition": ASSETS / SHIPPED_RECOGNITION} if "learned" in report["paths"] else {}
    report["provenance"] = run_record(data={"split": args.data}, seed=args.seed,
                                      checkpoints=weights)
    print(json.dumps({k: v for k, v in report.items() if k != "provenance"}, indent=2))
    if args.json:
        write_json_atomic(args.json, report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
