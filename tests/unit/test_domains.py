"""Cell profiles (sim_bridge.cell.domains): lookup, validation, what the shifted world applies,
and generation from it (deterministic, different from the train domain)."""

from __future__ import annotations

import json
import math
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from sim_bridge.cell.config import CameraConfig, CellConfig
from sim_bridge.cell.domains import DOMAINS, Domain, domain
from sqpd_core.data.objects import object_library
from sqpd_core.geometry.transforms import make_pose, rot_z

#: A tiny run: 2 tuples, no clouds.
TINY = {"tuples": 2, "min_objects": 2, "max_objects": 2, "seed": 5, "pushes": 2,
        "store_cloud": False}


def test_train_is_exactly_the_defaults() -> None:
    train = domain("train")
    assert train == Domain("train", CellConfig(), CameraConfig(), 0.05)
    assert set(DOMAINS) == {"train", "shifted"}
    assert all(DOMAINS[name].name == name for name in DOMAINS)


def test_shifted_differs_in_physics_sensor_and_push_speed() -> None:
    train, shifted = domain("train"), domain("shifted")
    for name in ("object_lateral_friction", "table_lateral_friction", "object_mass_scale",
                 "object_com_offset"):
        assert getattr(shifted.cell, name) != getattr(train.cell, name), name
    assert shifted.camera.depth_noise and not train.camera.depth_noise
    assert shifted.push_speed > train.push_speed
    # The layout is the same cell: only physics, sensor noise and speed change.
    assert shifted.cell.geometry == train.cell.geometry
    assert shifted.camera.intrinsics.tolist() == train.camera.intrinsics.tolist()


def test_unknown_name_lists_the_known_ones() -> None:
    with pytest.raises(ValueError, match="unknown domain 'lab'; known: train, shifted"):
        domain("lab")


@pytest.mark.parametrize("speed", [0.0, -0.05, math.nan, math.inf])
def test_domain_refuses_a_bad_push_speed(speed: float) -> None:
    with pytest.raises(ValueError, match="push_speed"):
        Domain("x", CellConfig(), CameraConfig(), speed)


def test_domain_refuses_wrong_types_and_empty_name() -> None:
    with pytest.raises(ValueError, match="cell"):
        Domain("x", CameraConfig(), CameraConfig(), 0.05)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="camera"):
        Domain("x", CellConfig(), CellConfig(), 0.05)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="name"):
        Domain("", CellConfig(), CameraConfig(), 0.05)


@pytest.mark.parametrize(("field", "value"), [
    ("object_mass_scale", 0.0), ("object_mass_scale", -1.0), ("object_mass_scale", math.nan),
    ("object_com_offset", (0.6, 0.0, 0.0)), ("object_com_offset", (0.0, 0.0, -0.51)),
    ("object_com_offset", (0.0, 0.0)), ("object_com_offset", (0.0, math.nan, 0.0)),
])
def test_cell_refuses_bad_mass_scale_and_com_offset(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        CellConfig(**{field: value})


def test_com_offset_is_stored_as_a_float_tuple() -> None:
    cell = CellConfig(object_com_offset=[0.5, -0.5, 0])  # type: ignore[arg-type]
    assert cell.object_com_offset == (0.5, -0.5, 0.0)
    hash(cell)


def test_generate_config_refuses_an_unknown_domain() -> None:
    from sim_bridge.datagen.generate import GenerateConfig

    with pytest.raises(ValueError, match="domain must be one of"):
        GenerateConfig(tuples=1, domain="lab")


@pytest.mark.sim
@pytest.mark.parametrize("name", ["train", "shifted"])
def test_world_applies_mass_com_and_friction(name: str) -> None:
    from sim_bridge.cell.world import SimWorld

    profile = domain(name)
    cell = profile.cell
    box, cylinder = object_library("known")[0], object_library("known")[-1]
    poses = np.stack([make_pose(rot_z(0.3), [0.40, 0.0, 0.30]),
                      make_pose(rot_z(-1.0), [0.50, 0.1, 0.30])])
    with SimWorld(cell, profile.camera) as world:
        world.spawn_objects([box, cylinder], poses)
        c = world.client
        for spec, body in zip((box, cylinder), world.object_ids, strict=True):
            info = c.getDynamicsInfo(body, -1)
            assert info[0] == pytest.approx(spec.mass * cell.object_mass_scale, rel=1e-9)
            np.testing.assert_allclose(info[3], np.asarray(cell.object_com_offset)
                                       * spec.half_extents, atol=1e-12)
            assert info[1] == pytest.approx(cell.object_lateral_friction)
            assert info[7] == pytest.approx(cell.object_spinning_friction)
        table = c.getDynamicsInfo(world.table_id, -1)
        assert table[1] == pytest.approx(cell.table_lateral_friction)
        # The reported poses are the geometric body frames, not the centres of mass.
        np.testing.assert_allclose(world.object_poses(), poses, atol=1e-9)
        centre_of_mass = np.asarray(c.getBasePositionAndOrientation(world.object_ids[0])[0])
        expected = poses[0, :3, :3] @ (np.asarray(cell.object_com_offset) * box.half_extents)
        np.testing.assert_allclose(centre_of_mass - poses[0, :3, 3], expected, atol=1e-9)


@pytest.mark.sim
def test_shifted_scenes_settle_on_the_table() -> None:
    from sim_bridge.cell.world import SimWorld

    profile = domain("shifted")
    with SimWorld(profile.cell, profile.camera) as world:
        for seed in range(3):
            assert world.random_drop("known", 4, np.random.default_rng(seed))
            heights = world.object_poses()[:, 2, 3]
            assert np.all(heights > profile.cell.geometry.table_z)


def _tuple_bytes(directory: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(directory.glob("*.npz"))}


@pytest.mark.sim
def test_shifted_generation_is_deterministic_and_differs_from_train(tmp_path: Path) -> None:
    from sim_bridge.datagen.generate import GenerateConfig, generate

    shifted = GenerateConfig(**TINY, domain="shifted")
    for run in ("a", "b"):
        report = generate(tmp_path / run, shifted, progress_bar=False)
        assert report.total == 2
    first = _tuple_bytes(tmp_path / "a")
    assert len(first) == 2 and first == _tuple_bytes(tmp_path / "b")
    assert json.loads((tmp_path / "a" / "generate.json").read_text())["domain"] == "shifted"
    generate(tmp_path / "train", GenerateConfig(**TINY), progress_bar=False)
    train = _tuple_bytes(tmp_path / "train")
    assert len(train) == 2
    assert all(first[name] != train.get(name) for name in first)


@pytest.mark.sim
def test_a_run_from_before_domains_resumes_as_train_only(tmp_path: Path) -> None:
    from sim_bridge.datagen.generate import GenerateConfig, generate

    out = tmp_path / "old"
    out.mkdir()
    stored = asdict(GenerateConfig(**TINY))
    del stored["domain"]  # what generate.json held before domains existed
    (out / "generate.json").write_text(json.dumps(stored))
    with pytest.raises(RuntimeError, match="other arguments"):
        generate(out, GenerateConfig(**TINY, domain="shifted"), progress_bar=False)
    assert generate(out, GenerateConfig(**TINY), progress_bar=False).total == 2
