"""The learned perception path (appendix C.1): DGCNN segmentation with the Hungarian loss, the
recognition network with the Gross-Boult loss and its upright post-processing, the shared
training loop, and the shipped weights on the simulator clouds of ``tests/data/push_small``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from sqpd_core.data.objects import ShapeClass
from sqpd_core.perception.dgcnn import (
    LearnedSegmenter,
    SegmentationNet,
    SegNetConfig,
    hungarian_loss,
    load_segmenter,
    vote_labels,
)
from sqpd_core.perception.metrics import position_error, segmentation_score
from sqpd_core.perception.recognition_net import (
    RecNetConfig,
    RecognitionInputConfig,
    RecognitionNet,
    load_recognizer,
    torch_signed_radial_distance,
    upright_superquadric,
)
from sqpd_core.perception.recognition_training import (
    ObjectSamples,
    RecognitionTask,
    recognition_scores,
)
from sqpd_core.perception.seg_training import LabelledClouds, SegmentationTask
from sqpd_core.perception.training_loop import LoopConfig, train_task
from sqpd_core.superquadrics.functions import signed_radial_distance

DATA = Path(__file__).resolve().parents[1] / "data" / "push_small"
# The shipped weights on every 4th push_small cloud (50 clouds, 1-4 objects), measured once:
# segmentation of the stored clouds; recognition on their true segments (>= 15 points, 126
# objects). All 200 clouds give mIoU 0.70, count 0.68; 0.74 cm, Chamfer 0.78 cm (499 objects).
SUBSET = 50
SHIPPED_MIOU = 0.712
SHIPPED_COUNT = 0.62
SHIPPED_POSITION_CM = 0.734
SHIPPED_CHAMFER_CM = 0.781


@pytest.fixture(autouse=True)
def one_thread():
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


@pytest.fixture(scope="module")
def clouds() -> LabelledClouds:
    return LabelledClouds.from_dir(DATA, progress=False)


def _seeded_seg_net(seed: int = 0) -> SegmentationNet:
    torch.manual_seed(seed)
    return SegmentationNet(SegNetConfig())


def test_hungarian_loss_ignores_instance_ids_and_prefers_the_right_partition() -> None:
    rng = np.random.default_rng(0)
    labels = rng.integers(0, 4, size=(2, 60))  # 0 = none, objects 1..3
    # Logits that put object j in slot (j + 1) mod 4 + 1: right partition, arbitrary slots.
    slot = np.where(labels > 0, (labels + 1) % 4 + 1, 0)
    logits = torch.from_numpy(4.0 * np.eye(5)[slot].transpose(0, 2, 1)
                              + rng.normal(0, 0.1, (2, 5, 60)))
    loss = hungarian_loss(logits, torch.from_numpy(labels))
    renamed = np.array([0, 3, 1, 2])[labels]  # the same partition under other ids
    assert float(hungarian_loss(logits, torch.from_numpy(renamed))) == pytest.approx(
        float(loss), abs=1e-12)
    wrong = labels.copy()
    wrong[:, :30] = np.where(wrong[:, :30] == 1, 2, wrong[:, :30])  # part of object 1 -> 2
    assert float(hungarian_loss(logits, torch.from_numpy(wrong))) > float(loss) + 0.1


def test_output_shapes_and_exponent_bounds() -> None:
    torch.manual_seed(0)
    seg = SegmentationNet(SegNetConfig()).eval()
    assert seg(torch.randn(2, 3, 64)).shape == (2, 5, 64)
    rec = RecognitionNet(RecNetConfig()).eval()
    for scale in (1.0, 1e4):  # huge inputs saturate the squashing
        out = rec(scale * torch.randn(3, 4, 64))
        assert out.position.shape == (3, 3) and out.sizes.shape == (3, 3)
        torch.testing.assert_close(out.quaternion.norm(dim=1), torch.ones(3))
        assert ((out.exponents >= 0.2) & (out.exponents <= 1.7)).all()
        assert out.exponents.shape == (3, 2)


def test_torch_radial_distance_is_the_numpy_one() -> None:
    rng = np.random.default_rng(1)
    sizes = rng.uniform(0.2, 2.0, (6, 3))
    e1, e2 = rng.uniform(0.2, 1.7, 6), rng.uniform(0.2, 1.7, 6)
    points = rng.normal(0, 1.5, (6, 50, 3))
    expected = signed_radial_distance(points, sizes[:, None], e1[:, None], e2[:, None])
    got = torch_signed_radial_distance(torch.from_numpy(points), torch.from_numpy(sizes),
                                       torch.from_numpy(e1), torch.from_numpy(e2))
    np.testing.assert_allclose(got.numpy(), expected, rtol=1e-9, atol=1e-12)


def test_upright_post_processing_aligns_the_shape() -> None:
    lying = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # body x vertical
    pose, sizes, e1, e2 = upright_superquadric(
        np.array([0.4, 0.1, 0.5]), lying, np.array([0.05, 0.02, 0.03]),
        np.array([0.3, 0.25]), table_z=0.243, shape_class=ShapeClass.BOX, snap=True)
    assert (e1, e2) == (0.2, 0.2)
    np.testing.assert_allclose(pose[:3, 2], [0, 0, 1])
    np.testing.assert_allclose(pose[:3, :3].T @ pose[:3, :3], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(sizes, [0.02, 0.03, 0.05])  # y, z, then the vertical x
    assert pose[2, 3] == pytest.approx(0.243 + 0.05)
    _, sizes, e1, e2 = upright_superquadric(
        np.zeros(3), np.eye(3), np.array([0.03, 0.05, 0.04]), np.array([0.3, 0.9]),
        table_z=0.0, shape_class=ShapeClass.CYLINDER, snap=True)
    assert (e1, e2) == (0.2, 1.0)
    np.testing.assert_allclose(sizes, [0.04, 0.04, 0.04])
    _, _, e1, e2 = upright_superquadric(np.zeros(3), np.eye(3), np.full(3, 0.03),
                                        np.array([0.3, 0.9]), table_z=0.0,
                                        shape_class=ShapeClass.CYLINDER, snap=False)
    assert (e1, e2) == pytest.approx((0.3, 0.9))


def test_neighbour_vote_removes_isolated_labels() -> None:
    points = np.column_stack([np.linspace(0, 1, 40), np.zeros(40), np.zeros(40)])
    labels = np.repeat([1, 2], 20)
    noisy = labels.copy()
    noisy[[5, 30]] = [2, 1]
    np.testing.assert_array_equal(vote_labels(points, noisy, 5), labels)


def _loss_drops(task, steps: int, batch: np.ndarray) -> tuple[float, float]:
    """The loss on a fixed batch and draw before and after ``steps`` Adam steps."""
    optimizer = torch.optim.Adam(task.net.parameters(), lr=2e-3)
    task.net.train()
    before = float(task.loss(batch, np.random.default_rng(0)).detach())
    for step in range(steps):
        loss = task.loss(batch, np.random.default_rng(step))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return before, float(task.loss(batch, np.random.default_rng(0)).detach())


def test_a_few_steps_reduce_both_losses(clouds: LabelledClouds) -> None:
    few = LabelledClouds(clouds.clouds[::50], clouds.labels[::50], clouds.table_z[::50])
    seg = SegmentationTask(_seeded_seg_net(), few, few, points=128)
    before, after = _loss_drops(seg, 25, np.arange(4))
    assert after < 0.8 * before
    samples = ObjectSamples.from_dir(DATA, min_points=15, limit=8, progress=False)
    torch.manual_seed(0)
    rec = RecognitionTask(RecognitionNet(RecNetConfig()), samples, samples,
                          RecognitionInputConfig(num_points=64))
    before, after = _loss_drops(rec, 25, np.arange(8))
    assert after < 0.5 * before


def test_training_loop_checkpoints_and_resumes(clouds: LabelledClouds, tmp_path: Path) -> None:
    few = LabelledClouds(clouds.clouds[:4], clouds.labels[:4], clouds.table_z[:4])
    config = LoopConfig(epochs=2, batch_size=2, checkpoint_every=3, max_minutes=5.0)
    task = SegmentationTask(_seeded_seg_net(), few, few, points=64)
    log = train_task(task, config, tmp_path, {"seed": 0}, progress=False)
    assert log["steps"] == log["total_steps"] == 4
    assert [h["step"] for h in log["history"]] == [3, 4]
    assert (tmp_path / "best.pt").exists()
    longer = LoopConfig(epochs=3, batch_size=2, checkpoint_every=3, max_minutes=5.0)
    again = train_task(SegmentationTask(_seeded_seg_net(1), few, few, points=64), longer,
                       tmp_path, {"seed": 0}, progress=False)
    assert again["steps"] == 6 and [h["step"] for h in again["history"]] == [3, 4, 6]
    with pytest.raises(ValueError, match="batch_size"):
        train_task(task, LoopConfig(epochs=3, batch_size=1), tmp_path, {}, progress=False)


def test_shipped_segmenter_on_push_small() -> None:
    """Stored clouds (the preprocessing's cut, a few table points labelled 0). On all 200:
    mIoU 0.70, count right in 0.68 (1 object: 0.99 / 1.00; 2: 0.70 / 0.70; 3: 0.59 / 0.44;
    4: 0.53 / 0.58); the geometric path scores 0.88 / 0.79 on them."""
    clouds = LabelledClouds.from_dir(DATA, limit=SUBSET, progress=False)
    shipped = load_segmenter()
    miou, count = [], []
    for cloud, labels, table_z in zip(clouds.clouds, clouds.labels, clouds.table_z,
                                      strict=True):
        segmenter = LearnedSegmenter(shipped.net, float(table_z), shipped.config)
        score = segmentation_score(labels, segmenter.segment(cloud))
        miou.append(score.miou)
        count.append(score.count_correct)
    assert np.mean(miou) > SHIPPED_MIOU - 0.03
    assert np.mean(count) > SHIPPED_COUNT - 0.08


def test_shipped_recognizer_on_true_segments_of_push_small() -> None:
    """True segments and table height. The class is not asserted: the shipped exponent head
    predicts a rounded shape for every object (class accuracy 0.49, the share of cylinders)."""
    samples = ObjectSamples.from_dir(DATA, min_points=15, limit=SUBSET, progress=False)
    scores = recognition_scores(load_recognizer(), samples)
    assert scores["val_position_cm"] < SHIPPED_POSITION_CM * 1.15
    assert scores["val_chamfer_cm"] < SHIPPED_CHAMFER_CM * 1.15
    fit = load_recognizer().recognise(samples.clouds.clouds[0], samples.clouds.labels[0],
                                      float(samples.clouds.table_z[0]))[0]
    assert position_error(fit.pose, samples.poses[0]) < 0.03
    np.testing.assert_allclose(fit.pose[:3, 2], [0.0, 0.0, 1.0])
    assert fit.pose[2, 3] == pytest.approx(float(samples.clouds.table_z[0]) + fit.sizes[2])


def test_learned_segmenter_handles_tiny_and_bad_clouds() -> None:
    segmenter = LearnedSegmenter(_seeded_seg_net().eval())
    assert segmenter.segment(np.zeros((0, 3))).shape == (0,)
    assert segmenter.segment(np.zeros((1, 3))).tolist() == [0]
    labels = segmenter.segment(np.random.default_rng(0).normal(0.3, 0.05, (40, 3)))
    assert labels.shape == (40,) and labels.dtype == np.uint32
    with pytest.raises(ValueError, match="finite"):
        segmenter.segment(np.full((5, 3), np.nan))
