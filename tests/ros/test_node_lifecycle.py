"""Each node executable as `ros2 run` starts it: refuses bad parameters at start, declares exactly
the parameters of sqpd_params.yaml (described, ranged, read-only), and stops cleanly on SIGINT.

Every wait is on an event (a process exit, a service or action server appearing, a message)
with a timeout; nothing sleeps for a fixed time.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from rcl_interfaces.msg import ParameterType
from rclpy.action import ActionClient
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import PointCloud2

from sqpd_interfaces.action import MoveGripper
from sqpd_interfaces.msg import SuperquadricArray
from sqpd_interfaces.srv import PredictPush
from sqpd_ros.conversions import superquadric_msg
from sqpd_ros.runner import EXIT_BAD_PARAMETER

pytestmark = pytest.mark.ros

PARAMS_FILE = (Path(__file__).resolve().parents[2] / "ros2_ws" / "src" / "sqpd_bringup"
               / "config" / "sqpd_params.yaml")
#: Signs of an unclean exit in a node's output.
UNCLEAN = ("Traceback", "exception was never retrieved")

#: (executable, --ros-args overrides, refused parameter, how its value is printed).
BAD_PARAMETERS = [
    ("sim_bridge", ["tick_rate:=0.0"], "tick_rate", "0.0"),
    ("sim_bridge", ["tick_rate:=20.0", "camera_rate:=30.0"], "camera_rate", "30.0"),
    ("sim_bridge", ["hand_to_camera:=[0.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.5]"], "hand_to_camera",
     "[0.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.5]"),
    ("dynamics_server", ["backend:=nope"], "backend", "'nope'"),
    ("dynamics_server", ["precision:=float16"], "precision", "'float16'"),
    ("dynamics_server", ["max_objects:=0"], "max_objects", "0"),
    ("dynamics_server", ["device:=tpu"], "device", "'tpu'"),
    ("dynamics_server", ["num_threads:=-1"], "num_threads", "-1"),
    ("dynamics_server", ["checkpoint:=/nonexistent/sqpdnet.pt"], "checkpoint",
     "'/nonexistent/sqpdnet.pt'"),
    ("cloud_preprocessor", ["arm_id:=ur5"], "arm_id", "'ur5'"),
    ("cloud_preprocessor", ["camera_mount:=static", "base_to_camera:=[0.0, 0.0, 0.0, 1.0]"],
     "base_to_camera", "[0.0, 0.0, 0.0, 1.0]"),
    ("cloud_preprocessor", ["num_points:=0"], "num_points", "0"),
    ("segmentation", ["method:=dgcnn"], "method", "'dgcnn'"),
    ("segmentation", ["method:=learned", "checkpoint:=/nonexistent/seg.pt"], "checkpoint",
     "'/nonexistent/seg.pt'"),
    ("segmentation", ["viewpoint:=[0.3, 0.0]"], "viewpoint", "[0.3, 0.0]"),
    ("recognition", ["mesh_resolution:=0"], "mesh_resolution", "0"),
    ("recognition", ["arm_id:=ur5"], "arm_id", "'ur5'"),
    ("recognition", ["checkpoint:=/some/recognition.pt"], "checkpoint",
     "'/some/recognition.pt'"),
]


#: The topic each node that has no service or action publishes: (type, name).
OUTPUTS = {"cloud_preprocessor": (PointCloud2, "/sqpd/scene_cloud"),
           "segmentation": (PointCloud2, "/sqpd/segmented_cloud"),
           "recognition": (SuperquadricArray, "/sqpd/objects")}


def _yaml_parameters(node_name: str) -> dict:
    return yaml.safe_load(PARAMS_FILE.read_text())[node_name]["ros__parameters"]


def _cell_parameters(ros, node_name: str) -> dict:
    """The node's parameters read over DDS, without the ones rclpy declares on every node."""
    own = set(ros.node.get_parameters_by_prefix(""))  # use_sim_time, start_type_description...
    return {name: value for name, value in ros.parameters(node_name).items() if name not in own}


def _values(parameters: dict) -> dict:
    """name -> value as YAML loads it (arrays as lists)."""
    return {name: value if isinstance(value, str | bool | int | float) else list(value)
            for name, (value, _) in parameters.items()}


def _check_descriptors(parameters: dict) -> None:
    for name, (_, descriptor) in parameters.items():
        assert descriptor.description, f"{name} has no description"
        assert descriptor.read_only, f"{name} is read at start only, so it must be read-only"
        if descriptor.type == ParameterType.PARAMETER_DOUBLE:
            assert len(descriptor.floating_point_range) == 1, f"{name} has no range"
        elif descriptor.type == ParameterType.PARAMETER_INTEGER:
            assert len(descriptor.integer_range) == 1, f"{name} has no range"
        elif descriptor.type != ParameterType.PARAMETER_BOOL:
            assert descriptor.additional_constraints, f"{name} does not say what is allowed"


def _wait_ready(ros, proc, executable: str) -> None:
    """Until the node's main interface is on the graph."""
    if executable == "sim_bridge":
        gripper = ActionClient(ros.node, MoveGripper, "/sim/gripper/move")
        ready = gripper.server_is_ready
    elif executable in OUTPUTS:
        ready = ros.node.create_subscription(*OUTPUTS[executable], lambda _: None,
                                             qos_profile_sensor_data).get_publisher_count
    else:
        ready = ros.node.create_client(PredictPush, "/sqpd/predict_push").service_is_ready
    assert ros.spin_until(ready, 60.0), proc.log()


@pytest.mark.parametrize(("executable", "overrides", "name", "shown"), BAD_PARAMETERS,
                         ids=[f"{e}-{o[-1]}" for e, o, _, _ in BAD_PARAMETERS])
def test_bad_parameter_is_refused_at_start(launch, executable: str, overrides: list[str],
                                           name: str, shown: str) -> None:
    args = [arg for override in overrides for arg in ("-p", override)]
    proc = launch(executable, "--ros-args", *args)
    assert proc.wait(60.0) == EXIT_BAD_PARAMETER, proc.log()
    log = proc.log()
    refusals = [line for line in log.splitlines() if "refused" in line]
    assert len(refusals) == 1, log
    assert f"parameter '{name}' = {shown} refused; allowed: " in refusals[0], log
    assert not any(sign in log for sign in UNCLEAN), log


@pytest.mark.parametrize("executable", ["sim_bridge", "dynamics_server", "cloud_preprocessor",
                                        "segmentation", "recognition"])
def test_params_file_sets_exactly_the_declared_parameters(launch, ros, executable: str,
                                                          tmp_path: Path) -> None:
    # The file as shipped, with one value changed, so that applying it shows.
    content = yaml.safe_load(PARAMS_FILE.read_text())
    changed = {"sim_bridge": ("seed", 5), "dynamics_server": ("backend", "static"),
               "cloud_preprocessor": ("seed", 3), "segmentation": ("viewpoint", [0.3, 0.0, 1.2]),
               "recognition": ("seed", 3)}[executable]
    content[executable]["ros__parameters"][changed[0]] = changed[1]
    params_file = tmp_path / "params.yaml"
    params_file.write_text(yaml.safe_dump(content))
    proc = launch(executable, "--ros-args", "--params-file", str(params_file))
    _wait_ready(ros, proc, executable)
    declared = _cell_parameters(ros, executable)
    expected = content[executable]["ros__parameters"]
    assert set(declared) == set(expected), "sqpd_params.yaml and the node's parameters differ"
    assert _values(declared) == expected
    _check_descriptors(declared)


def test_sim_bridge_starts_with_the_file_defaults_and_stops_cleanly(launch, ros) -> None:
    proc = launch("sim_bridge")
    _wait_ready(ros, proc, "sim_bridge")
    declared = _cell_parameters(ros, "sim_bridge")
    assert _values(declared) == _yaml_parameters("sim_bridge"), "the file holds the defaults"
    # Busy at the signal, as when the bug showed: rendering for a subscriber, a gripper goal
    # running (its feedback arriving).
    clouds: list[PointCloud2] = []
    ros.node.create_subscription(PointCloud2, "/points2", clouds.append, qos_profile_sensor_data)
    assert ros.spin_until(lambda: clouds, 60.0), proc.log()
    feedback: list[float] = []
    gripper = ActionClient(ros.node, MoveGripper, "/sim/gripper/move")
    sent = gripper.send_goal_async(MoveGripper.Goal(width=0.0, speed=0.01),
                                   feedback_callback=lambda m: feedback.append(m.feedback.width))
    assert ros.spin_until(lambda: sent.done() and feedback, 30.0), proc.log()
    assert proc.stop() == 0, proc.log()
    assert not any(sign in proc.log() for sign in UNCLEAN), proc.log()


def test_dynamics_server_starts_with_the_file_defaults_and_stops_cleanly(launch, ros) -> None:
    proc = launch("dynamics_server")
    _wait_ready(ros, proc, "dynamics_server")
    declared = _cell_parameters(ros, "dynamics_server")
    assert _values(declared) == _yaml_parameters("dynamics_server"), "the file holds the defaults"
    client = ros.node.create_client(PredictPush, "/sqpd/predict_push")
    assert ros.spin_until(client.service_is_ready, 30.0)
    table_z = declared["table_z"][0]
    request = PredictPush.Request(
        objects=[superquadric_msg(0, [0.4, 0.0, table_z + 0.03], [0, 0, 0, 1.0],
                                  [0.03, 0.03, 0.03], 0.2, 0.2)],
        action_frame=PredictPush.Request.ABSOLUTE, horizon=1,
        actions=np.array([0.3, 0.0, table_z + 0.02, 0.0]))
    assert ros.call(client, request, timeout=60.0).success
    assert proc.stop() == 0, proc.log()
    assert not any(sign in proc.log() for sign in UNCLEAN), proc.log()


#: Every node executable, and the one that runs them all in one process.
EXECUTABLES = ("sim_bridge", "cloud_preprocessor", "segmentation", "recognition",
               "dynamics_server", "push_executor", "mpc_planner", "live_view")


def test_cell_runs_the_nodes_the_launch_files_start() -> None:
    from sqpd_bringup.cell_graph import CELL_NODES

    from sqpd_ros.cell import CELL_NODE_CLASSES, DEFAULT_NODES

    assert ("sim_bridge", *CELL_NODES) == DEFAULT_NODES
    assert set(CELL_NODE_CLASSES) == set(EXECUTABLES)
    assert set(yaml.safe_load(PARAMS_FILE.read_text())) == set(EXECUTABLES)


@pytest.mark.parametrize("executable", [*EXECUTABLES, "cell"])
def test_a_parameter_file_with_an_unknown_name_is_refused(launch, executable: str,
                                                          tmp_path: Path) -> None:
    # A misspelt parameter would otherwise be ignored without a word.
    node = "mpc_planner" if executable == "cell" else executable
    content = yaml.safe_load(PARAMS_FILE.read_text())
    content[node]["ros__parameters"]["sead"] = 3
    params_file = tmp_path / "params.yaml"
    params_file.write_text(yaml.safe_dump(content))
    proc = launch(executable, "--ros-args", "--params-file", str(params_file))
    assert proc.wait(120.0) == EXIT_BAD_PARAMETER, proc.log()
    log = proc.log()
    assert f"[{node}]: parameter 'sead' = 3 refused; allowed: a parameter this node declares" \
        in log, log
    assert not any(sign in log for sign in UNCLEAN), log


@pytest.mark.parametrize("executable", ["sim_bridge", "cell"])
def test_an_unreadable_parameter_file_is_refused(launch, executable: str,
                                                 tmp_path: Path) -> None:
    params_file = tmp_path / "params.yaml"
    params_file.write_text("sim_bridge:\n  ros__parameters:\n    seed: [1, 2\n")
    proc = launch(executable, "--ros-args", "--params-file", str(params_file))
    assert proc.wait(60.0) == EXIT_BAD_PARAMETER, proc.log()
    log = proc.log()
    assert "rcl refused to start (command line, parameter file or security settings): failed " \
        f"to initialize rcl: Couldn't parse params file: '--params-file {params_file}'" in log, log
    assert not any(sign in log for sign in UNCLEAN), log


def test_cell_starts_every_node_with_the_shipped_file_logs_them_and_stops_cleanly(
        launch, ros, tmp_path: Path) -> None:
    # The shipped file, on free ports for the live view (a developer's demo may hold 9090).
    content = yaml.safe_load(PARAMS_FILE.read_text())
    content["live_view"]["ros__parameters"].update(web_port=19190, grpc_port=19876)
    params_file = tmp_path / "params.yaml"
    params_file.write_text(yaml.safe_dump(content))
    proc = launch("cell", "--live-view", "--ros-args", "--params-file", str(params_file))
    names = set(EXECUTABLES)
    assert ros.spin_until(lambda: names <= set(ros.node.get_node_names()), 120.0), proc.log()
    for name in EXECUTABLES:
        declared = _cell_parameters(ros, name)
        assert _values(declared) == content[name]["ros__parameters"], name
        _check_descriptors(declared)
    log = proc.log()
    for name in EXECUTABLES:  # each node's resolved parameters, one line
        lines = [line for line in log.splitlines() if f"[{name}]: parameters: " in line]
        assert len(lines) == 1, log
        for key, value in content[name]["ros__parameters"].items():
            assert f"{key}={value!r}" in lines[0], (key, lines[0])
    assert proc.stop(30.0) == 0, proc.log()
    assert not any(sign in proc.log() for sign in UNCLEAN), proc.log()


@pytest.mark.parametrize("executable", EXECUTABLES)
def test_every_executable_starts_with_the_shipped_file_logs_its_parameters_and_stops_cleanly(
        launch, ros, executable: str, tmp_path: Path) -> None:
    content = yaml.safe_load(PARAMS_FILE.read_text())
    content["live_view"]["ros__parameters"].update(web_port=19290, grpc_port=19976)
    params_file = tmp_path / "params.yaml"
    params_file.write_text(yaml.safe_dump(content))
    proc = launch(executable, "--ros-args", "--params-file", str(params_file))
    assert ros.spin_until(lambda: executable in ros.node.get_node_names()
                          or not proc.alive(), 120.0), proc.log()
    expected = content[executable]["ros__parameters"]
    assert _values(_cell_parameters(ros, executable)) == expected
    assert ros.spin_until(lambda: f"[{executable}]: parameters: " in proc.log(), 30.0)
    line = next(x for x in proc.log().splitlines() if f"[{executable}]: parameters: " in x)
    assert all(f"{key}={value!r}" in line for key, value in expected.items()), line
    assert proc.stop(30.0) == 0, proc.log()
    assert not any(sign in proc.log() for sign in UNCLEAN), proc.log()
