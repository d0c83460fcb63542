"""Point-cloud preprocessing: workspace crop, table removal, resampling to 2048 points."""

from __future__ import annotations

import numpy as np
import pytest

from sqpd_core.perception.preprocess import PreprocessConfig, preprocess_cloud, resample

CONFIG = PreprocessConfig()
TABLE_Z = CONFIG.geometry.table_z


def test_crop_removes_table_outside_points_and_nans_and_keeps_labels() -> None:
    rng = np.random.default_rng(0)
    table = np.column_stack([rng.uniform(0.15, 0.66, 3000), rng.uniform(-0.25, 0.25, 3000),
                             np.full(3000, TABLE_Z)])
    box = np.column_stack([rng.uniform(0.38, 0.42, 3000), rng.uniform(-0.02, 0.02, 3000),
                           rng.uniform(TABLE_Z + 0.005, TABLE_Z + 0.05, 3000)])
    outside = box + [0.5, 0.0, 0.0]
    pts = np.concatenate([table, box, outside, np.full((10, 3), np.nan)]).astype(np.float32)
    labels = np.repeat(np.array([0, 1, 2, 0], dtype=np.uint8), [3000, 3000, 3000, 10])
    out, lab = preprocess_cloud(pts, labels, CONFIG, rng)
    assert out.shape == (2048, 3) and out.dtype == np.float32
    assert set(np.unique(lab)) == {1}
    assert (out[:, 2] > TABLE_Z).all() and np.isfinite(out).all()


def test_upsampling_adds_midpoints_with_neighbour_labels() -> None:
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(100, 3))
    labels = np.arange(100)
    out, lab = resample(pts, labels, 2048, rng)
    assert out.shape == (2048, 3) and lab.shape == (2048,)
    np.testing.assert_array_equal(out[:100], pts)
    # The first 100 new points each lie halfway between two original points, the second of which
    # gave it its label.
    mid = (pts[:, None, :] + pts[None, :, :]) / 2  # (100, 100, 3): mid[i, k]
    for p, label in zip(out[100:200], lab[100:200], strict=True):
        i, k = np.nonzero(np.linalg.norm(mid - p, axis=-1) < 1e-12)
        assert len(i) and label in labels[k]
    one, _ = resample(pts[:1], None, 5, rng)
    np.testing.assert_array_equal(one, np.repeat(pts[:1], 5, axis=0))


def test_resampling_is_seeded() -> None:
    pts = np.random.default_rng(2).normal(size=(5000, 3))
    a, _ = resample(pts, None, 2048, np.random.default_rng(7))
    b, _ = resample(pts, None, 2048, np.random.default_rng(7))
    np.testing.assert_array_equal(a, b)


def test_empty_workspace_and_bad_shapes_raise() -> None:
    with pytest.raises(ValueError, match="no point"):
        preprocess_cloud(np.zeros((10, 3), np.float32), None, CONFIG, np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"expected \(M, 3\)"):
        preprocess_cloud(np.zeros((10, 2), np.float32), None, CONFIG, np.random.default_rng(0))
    with pytest.raises(ValueError, match="num_points"):
        PreprocessConfig(num_points=0)
