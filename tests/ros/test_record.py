"""`sqpd record` as a user runs it, then what users do with the bag: it opens with rosbags' reader
and with the MCAP project's own reader (the format ros2 bag and Foxglove read), and
`sqpd dataset from-bag` cuts it into push tuples labelled by registration, whose errors against
the simulator's ground truth in the bag are far below those of "no motion" labels; and
`sqpd dataset truth-tuples` rewrites them with that ground truth (the diagnosis), and
`sqpd dataset truth-pushes` writes every cut push with it (the held-out set).

One recording (the shifted cell, a few random pushes through the whole node graph in 2-object
scenes of both object sets, then a 1-object scene) is shared by the tests of this module.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from sim_bridge.cell.domains import domain
from sqpd_core.data.bag_dataset import (
    bag_to_tuples,
    label_error_report,
    truth_pushes,
    truth_tuples,
)
from sqpd_core.data.dataset import load_tuple, tuple_paths

pytestmark = pytest.mark.ros

PUSHES = 5
RECORDED = {"/points2": "sensor_msgs/msg/PointCloud2",
            "/depth/camera_info": "sensor_msgs/msg/CameraInfo",
            "/joint_states": "sensor_msgs/msg/JointState",
            "/sqpd/objects": "sqpd_interfaces/msg/SuperquadricArray",
            "/sqpd/executed_pushes": "sqpd_interfaces/msg/ExecutedPush",
            "/sim/object_poses": "geometry_msgs/msg/PoseArray",
            "/sim/scene_objects": "sqpd_interfaces/msg/SuperquadricArray"}


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("record") / "shifted"
    done = subprocess.run(
        [sys.executable, "-m", "sqpd_core.cli", "record", "--pushes", str(PUSHES), "--out",
         str(out), "--domain", "shifted", "--num-objects", "2,1", "--task", "moving",
         "--pushes-per-scene", "2", "--seed", "3"],
        capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return out


def test_the_bag_opens_with_rosbags_and_the_mcap_reader(bag: Path) -> None:
    assert not bag.with_name(bag.name + ".part").exists()
    metadata = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert metadata["storage_identifier"] == "mcap" and metadata["version"] == 9
    [mcap_file] = bag.glob("*.mcap")
    assert mcap_file.name == f"{bag.name}.mcap"
    summary = json.loads((bag / "record.json").read_text())
    assert summary["messages"]["/sqpd/executed_pushes"] == PUSHES

    with AnyReader([bag]) as reader:
        assert {t: i.msgtype for t, i in reader.topics.items()} == RECORDED
        counts = {t: i.msgcount for t, i in reader.topics.items()}
        assert counts == summary["messages"]
        pushes = [c for c in reader.connections if c.topic == "/sqpd/executed_pushes"]
        messages = [reader.deserialize(raw, c.msgtype)
                    for c, _, raw in reader.messages(connections=pushes)]
        scenes = [c for c in reader.connections if c.topic == "/sim/scene_objects"]
        counts_per_scene = [len(reader.deserialize(raw, c.msgtype).objects)
                            for c, _, raw in reader.messages(connections=scenes)]
    # --num-objects 2,1: one scene per object set each; more scenes where pushes were refused
    assert counts_per_scene[:3] == [2, 2, 1]
    assert len(messages) == PUSHES and sum(m.success for m in messages) >= 2
    assert all(m.push_speed == pytest.approx(domain("shifted").push_speed) for m in messages)
    assert all((m.header.stamp.sec, m.header.stamp.nanosec) > (m.start.sec, m.start.nanosec)
               for m in messages)

    with mcap_file.open("rb") as stream:
        mcap = make_reader(stream).get_summary()
    channels = {c.topic: c for c in mcap.channels.values()}
    assert set(channels) == set(RECORDED)
    for topic, channel in channels.items():
        schema = mcap.schemas[channel.schema_id]
        assert channel.message_encoding == "cdr" and schema.encoding == "ros2msg"
        assert schema.name == RECORDED[topic] and schema.data  # the definition travels along
    assert sum(mcap.statistics.channel_message_counts.values()) == sum(counts.values())


@pytest.mark.parametrize(("settings", "message"), [
    ({"num_objects": ()}, "num_objects"), ({"num_objects": (2, 5)}, "num_objects"),
    ({"task": "grasping_large"}, "task"), ({"num_objects": (1, 3)}, "task moving")])
def test_a_bad_recording_setting_is_refused_before_anything_starts(
        settings: dict, message: str, tmp_path: Path) -> None:
    from sqpd_ros.record import RecordConfig

    with pytest.raises(ValueError, match=message):
        RecordConfig(pushes=5, out=tmp_path / "bag", **settings)


def test_from_bag_labels_pushes_better_than_no_motion(bag: Path, tmp_path: Path) -> None:
    report = bag_to_tuples(bag, tmp_path / "tuples", progress=False)
    assert report["pushes"] == PUSHES
    assert report["tuples"] + sum(report["skipped"].values()) == PUSHES
    assert report["tuples"] >= 2, report["skipped"]
    paths = tuple_paths(tmp_path / "tuples")
    assert len(paths) == report["tuples"]
    item = load_tuple(paths[0])
    assert item.poses_after.shape == item.poses_before.shape and item.push_distance > 0
    with pytest.raises(ValueError, match="holds push tuples already"):  # never mixes two runs
        bag_to_tuples(bag, tmp_path / "tuples", progress=False)

    errors = label_error_report(bag, tmp_path / "tuples")
    registration, unmoved = errors["registration"], errors["no_motion"]
    assert registration["count_labelled"] == unmoved["count_labelled"] > 0
    assert registration["position_cm"]["median"] < 0.5
    assert registration["position_cm"]["mean"] < unmoved["position_cm"]["mean"]
    assert registration["orientation_deg"]["median"] < 3.0


def test_truth_tuples_replace_the_labels_or_everything_with_the_truth(bag: Path,
                                                                       tmp_path: Path) -> None:
    bag_to_tuples(bag, tmp_path / "tuples", progress=False)
    labelled = {p.name: load_tuple(p) for p in tuple_paths(tmp_path / "tuples")}

    written, left_out = truth_tuples(bag, tmp_path / "tuples", tmp_path / "labels", "labels")
    assert written + left_out == len(labelled) and written > 0
    # the replaced labels are the reference label-error scores against: no error left
    errors = label_error_report(bag, tmp_path / "labels")["registration"]
    assert errors["count_labelled"] > 0 and errors["position_cm"]["mean"] < 1e-6
    for path in tuple_paths(tmp_path / "labels"):
        item, original = load_tuple(path), labelled[path.name]
        np.testing.assert_array_equal(item.poses_before, original.poses_before)
        np.testing.assert_array_equal(item.sizes, original.sizes)

    truth_tuples(bag, tmp_path / "tuples", tmp_path / "all", "all")
    with AnyReader([bag]) as reader:
        scenes = [c for c in reader.connections if c.topic == "/sim/scene_objects"]
        true_sizes = [np.array([o.size for o in reader.deserialize(raw, c.msgtype).objects])
                      for c, _, raw in reader.messages(connections=scenes)]
    for path in tuple_paths(tmp_path / "all"):
        item = load_tuple(path)
        assert any(s.shape == item.sizes.shape and np.allclose(s, item.sizes) for s in true_sizes)
        assert not np.array_equal(item.poses_before, labelled[path.name].poses_before)
    with pytest.raises(ValueError, match="replace_what"):
        truth_tuples(bag, tmp_path / "tuples", tmp_path / "x", "poses")

    # the held-out set: every cut push, labelled or not, with the same truth as "all"
    report = truth_pushes(bag, tmp_path / "held_out")
    assert report["tuples"] + sum(report["skipped"].values()) == PUSHES
    held_out = {p.name: load_tuple(p) for p in tuple_paths(tmp_path / "held_out")}
    assert len(held_out) == report["tuples"] > 0
    everything = {p.name: load_tuple(p) for p in tuple_paths(tmp_path / "all")}
    assert len(set(everything) - set(held_out)) <= report["skipped"].get("toppled", 0)
    for name in set(everything) & set(held_out):
        item = everything[name]
        np.testing.assert_allclose(held_out[name].poses_before, item.poses_before)
        np.testing.assert_allclose(held_out[name].poses_after, item.poses_after)
        np.testing.assert_allclose(held_out[name].sizes, item.sizes)
