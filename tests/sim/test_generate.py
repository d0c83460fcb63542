"""``sqpd generate``: byte-identical for a seed (any worker count), resumable, seeds differ."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sim_bridge.datagen.generate import GenerateConfig, generate
from sqpd_core.data.dataset import iter_split, tuple_paths

pytestmark = pytest.mark.sim

CONFIG = GenerateConfig(tuples=5, min_objects=1, max_objects=2, seed=11, pushes=2)


def _files(directory: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir())}


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("gen") / "ref"
    report = generate(out, CONFIG, workers=1, progress_bar=False)
    assert report.total == 5 and report.written == 5
    return out


def test_tuples_are_complete_and_split_by_object_count(reference: Path) -> None:
    tuples = list(iter_split(reference))
    assert len(tuples) == len(tuple_paths(reference)) == 5
    assert sorted(t.num_objects for t in tuples) == [1, 1, 1, 2, 2]  # quotas 3 + 2
    for t in tuples:
        assert t.cloud.shape == (2048, 3) and t.cloud_labels.max() <= t.num_objects
        moved = np.linalg.norm(t.poses_after[:, :2, 3] - t.poses_before[:, :2, 3], axis=1)
        assert moved.max() > 0.005, "every stored push moved some object"
        assert float(t.table_z) == pytest.approx(0.243)


def test_same_seed_is_byte_identical_with_two_workers(reference: Path, tmp_path: Path) -> None:
    generate(tmp_path / "b", CONFIG, workers=2, progress_bar=False)
    assert _files(tmp_path / "b") == _files(reference)


def test_a_different_seed_gives_different_scenes(reference: Path, tmp_path: Path) -> None:
    other = GenerateConfig(**{**CONFIG.__dict__, "seed": 12})
    generate(tmp_path / "c", other, workers=1, progress_bar=False)
    first = next(iter_split(tmp_path / "c"))
    assert not np.allclose(first.poses_before, next(iter_split(reference)).poses_before)


def test_an_interrupted_run_resumes_to_the_same_bytes(reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "d"
    out.mkdir()
    for name, data in _files(reference).items():  # a run that stopped after its first sequence
        if name.startswith("000000") or name == "generate.json":
            (out / name).write_bytes(data)
    report = generate(out, CONFIG, workers=1, progress_bar=False)
    assert report.written == 5 - json.loads((out / "000000.done").read_text())["tuples"]
    assert _files(out) == _files(reference)


def test_resuming_with_other_arguments_is_refused(reference: Path) -> None:
    with pytest.raises(RuntimeError, match="other arguments"):
        generate(reference, GenerateConfig(**{**CONFIG.__dict__, "seed": 99}), workers=1,
                 progress_bar=False)
