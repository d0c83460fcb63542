"""sim.launch.py and real.launch.py, on a machine without the ``launch`` package.

The launch files turn :mod:`sqpd_bringup.cell_graph`'s node specs into launch_ros Nodes, so the
graph is checked here as data: every node the files start is an executable of its package's
setup.py, every parameter they pass exists in that node's parameter file with the file's type,
every node of sqpd_params.yaml is started by the sim, and the calibration YAML is read and
checked. The launch files themselves are compiled and scanned (AST): every argument has a
description, every argument read is declared and every declared one is read, and the driver
nodes and includes get only parameters / arguments the pinned upstream versions declare. The
installed share directory (colcon build) holds the launch files, configs and the RViz config.
"""

from __future__ import annotations

import ast
import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml
from ament_index_python.packages import get_package_share_directory
from sqpd_bringup.cell_graph import (
    CELL_NODES,
    FASTDDS_PROFILE_FILE,
    FASTDDS_UDP_PROFILE_FILE,
    CellArgs,
    LaunchArgumentError,
    cell_nodes,
    fastdds_profile,
    load_hand_to_camera,
    parse_cell_args,
    viewer_node,
)

from sqpd_core.kinematics.franka import FrankaArm

ROOT = Path(__file__).resolve().parents[2]
SRC = ROOT / "ros2_ws" / "src"
BRINGUP = SRC / "sqpd_bringup"
#: The XML namespace of Fast DDS profiles.
DDS_NS = {"dds": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
LAUNCH = {name: BRINGUP / "launch" / f"{name}.launch.py" for name in ("sim", "real")}
PARAMS = yaml.safe_load((BRINGUP / "config" / "sqpd_params.yaml").read_text())
EXAMPLE = BRINGUP / "config" / "hand_to_camera.example.yaml"
ADAPTER_PARAMS = yaml.safe_load(
    (SRC / "sqpd_franka_adapter" / "config" / "gripper_adapter.yaml").read_text())
#: Parameters every rclpy node declares itself (not in the parameter files).
BUILTIN = {"use_sim_time"}
#: What the Azure Kinect driver's node declares (microsoft/Azure_Kinect_ROS_Driver, branch
#: humble at 6ffb95a, src/k4a_ros_device.cpp declare_parameter calls).
K4A_PARAMETERS = {
    "depth_enabled", "depth_mode", "color_enabled", "color_format", "color_resolution", "fps",
    "point_cloud", "rgb_point_cloud", "point_cloud_in_depth_frame", "sensor_sn",
    "recording_file", "recording_loop_enabled", "body_tracking_enabled",
    "body_tracking_smoothing_factor", "rescale_ir_to_mono8", "ir_mono8_scaling_factor",
    "imu_rate_target", "wired_sync_mode", "subordinate_delay_off_master_usec"}
#: The arguments franka_bringup's franka.launch.py declares (franka_ros2 v3.4.0).
FRANKA_LAUNCH_ARGUMENTS = {
    "robot_type", "arm_prefix", "namespace", "robot_ip", "load_gripper", "use_fake_hardware",
    "fake_sensor_commands", "joint_state_rate", "load_franka_robot_state_broadcaster",
    "controllers_yaml"}
#: Arguments each launch file must offer (issue 11).
REQUIRED_ARGUMENTS = {
    "sim": {"arm_id", "use_sim_time", "hand_to_camera_file", "params_file", "rviz"},
    "real": {"arm_id", "robot_ip", "camera_mode", "hand_to_camera_file", "use_sim_time",
             "table_z", "params_file", "rviz"},
}


def _console_scripts(package: str) -> set[str]:
    """Executable names of a package's setup.py ``console_scripts``."""
    tree = ast.parse((SRC / package / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values, strict=True):
                if isinstance(key, ast.Constant) and key.value == "console_scripts":
                    return {ast.literal_eval(e).split("=")[0].strip() for e in value.elts}
    raise AssertionError(f"{package}/setup.py has no console_scripts")


def _calls(tree: ast.AST, name: str) -> list[ast.Call]:
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call)
            and (getattr(n.func, "id", None) == name or getattr(n.func, "attr", None) == name)]


def _keyword(call: ast.Call, name: str) -> ast.expr | None:
    return next((kw.value for kw in call.keywords if kw.arg == name), None)


def _tree(name: str) -> ast.Module:
    source = LAUNCH[name].read_text()
    compile(source, str(LAUNCH[name]), "exec")
    return ast.parse(source)


def _declared(tree: ast.Module) -> dict[str, ast.Call]:
    return {ast.literal_eval(call.args[0]): call for call in _calls(tree, "DeclareLaunchArgument")}


def _yaml_type_matches(value: object, default: object) -> bool:
    if isinstance(default, list):
        return (isinstance(value, list) and len(value) == len(default)
                and all(type(v) is type(d) for v, d in zip(value, default, strict=True)))
    return type(value) is type(default)


# ---------------------------------------------------------------------------- the node graph
@pytest.mark.parametrize("simulated", [True, False])
def test_cell_nodes_are_executables_with_known_parameters(simulated: bool) -> None:
    args = CellArgs(arm_id="panda" if simulated else "fr3", use_sim_time=simulated,
                    hand_to_camera=(0.06, 0.01, 0.02, 0.0, 0.0, 0.0, 1.0), table_z=0.25,
                    gripper_action="/sqpd/gripper/move")
    specs = cell_nodes(args, simulated=simulated)
    assert [s.name for s in specs] == (["sim_bridge"] if simulated else []) + list(CELL_NODES)
    for spec in specs:
        assert spec.executable in _console_scripts(spec.package), spec
        file_params = PARAMS[spec.name]["ros__parameters"]
        assert set(spec.overrides) - BUILTIN <= set(file_params), spec.name
        for name, value in spec.overrides.items():
            if name not in BUILTIN:
                assert _yaml_type_matches(value, file_params[name]), (spec.name, name, value)
        assert spec.overrides["use_sim_time"] is simulated
    by_name = {s.name: s.overrides for s in specs}
    # Every node that has these parameters gets the launch argument's value.
    for name, params in by_name.items():
        file_params = PARAMS[name]["ros__parameters"]
        for key, value in (("arm_id", args.arm_id), ("table_z", 0.25)):
            assert (params.get(key) == value) == (key in file_params), (name, key)
        assert ("hand_to_camera" in params) == ("hand_to_camera" in file_params)
    assert by_name["push_executor"]["gripper_action"] == "/sqpd/gripper/move"


def test_sim_starts_every_node_of_the_parameter_file() -> None:
    args = CellArgs(arm_id="panda", use_sim_time=True)
    specs = cell_nodes(args, simulated=True)
    assert {s.name for s in specs} | {viewer_node(args).name} == set(PARAMS)
    # Nothing set: the parameter file's values stand (only the arm and the clock are set).
    assert all(set(s.overrides) <= {"use_sim_time", "arm_id"} for s in specs)


def test_parse_cell_args() -> None:
    args = parse_cell_args({"arm_id": "fr3", "use_sim_time": "False",
                            "hand_to_camera_file": str(EXAMPLE), "table_z": " 0.7 ",
                            "gripper_action": "/g"})
    assert args == CellArgs("fr3", False, (0.07, 0.0, 0.03, 0.0, 0.0, 0.0, 1.0), 0.7, "/g")
    defaults = parse_cell_args({"arm_id": "panda", "use_sim_time": "true"})
    assert defaults == CellArgs("panda", True, None, None, None)
    for bad, word in (({"use_sim_time": "yes"}, "use_sim_time"), ({"table_z": "high"}, "table_z"),
                      ({"table_z": "nan"}, "table_z"), ({"table_z": "inf"}, "table_z")):
        with pytest.raises(LaunchArgumentError, match=word):
            parse_cell_args({"arm_id": "fr3", "use_sim_time": "true", **bad})


# ---------------------------------------------------------------------------- calibration YAML
def test_example_calibration_is_the_nominal_mount() -> None:
    nominal = PARAMS["cloud_preprocessor"]["ros__parameters"]["hand_to_camera"]
    assert list(load_hand_to_camera(EXAMPLE, "fr3")) == nominal
    assert nominal == PARAMS["sim_bridge"]["ros__parameters"]["hand_to_camera"]


@pytest.mark.parametrize(("edit", "message"), [
    ({"parent_frame": "fr3_link8"}, "parent_frame must be 'fr3_hand'"),
    ({"child_frame": "camera_base"}, "child_frame must be 'depth_camera_link'"),
    ({"translation": {"x": 0.1, "y": 0.0}}, "translation must be a mapping with exactly"),
    ({"rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0, "extra": 1.0}}, "rotation must"),
    ({"translation": {"x": float("nan"), "y": 0.0, "z": 0.0}}, "translation.x must be a finite"),
    ({"rotation": {"x": 0.0, "y": 0.0, "z": True, "w": 1.0}}, "rotation.z must be a finite"),
    ({"rotation": {"x": 0.0, "y": 0.0, "z": "0", "w": 1.0}}, "rotation.z must be a finite"),
])
def test_calibration_refused(tmp_path: Path, edit: dict, message: str) -> None:
    data = {**yaml.safe_load(EXAMPLE.read_text()), **edit}
    path = tmp_path / "calibration.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(LaunchArgumentError, match=message.replace(".", r"\.")):
        load_hand_to_camera(path, "fr3")


def test_calibration_of_another_arm_or_no_file_refused(tmp_path: Path) -> None:
    with pytest.raises(LaunchArgumentError, match="parent_frame must be 'panda_hand'"):
        load_hand_to_camera(EXAMPLE, "panda")
    with pytest.raises(LaunchArgumentError, match="cannot be read"):
        load_hand_to_camera(tmp_path / "missing.yaml", "fr3")
    (tmp_path / "list.yaml").write_text("[1, 2]\n")
    with pytest.raises(LaunchArgumentError, match="expected a mapping"):
        load_hand_to_camera(tmp_path / "list.yaml", "fr3")


# ---------------------------------------------------------------------------- the launch files
@pytest.mark.parametrize("name", ["sim", "real"])
def test_launch_arguments_described_declared_and_used(name: str) -> None:
    tree = _tree(name)
    declared = _declared(tree)
    assert REQUIRED_ARGUMENTS[name] <= set(declared)
    for argument, call in declared.items():
        description = _keyword(call, "description")
        assert description is not None and len(ast.literal_eval(description)) > 20, argument
    read = {ast.literal_eval(c.args[0]) for c in _calls(tree, "arg") if c.args
            and isinstance(c.args[0], ast.Constant)}
    assert read == set(declared), "every argument read is declared and every declared one read"
    assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description"
               for n in tree.body)


def _nodes(tree: ast.Module) -> dict[tuple[str, str], ast.Call]:
    """(package, executable) -> the Node call, for Nodes with constant names."""
    nodes = {}
    for call in _calls(tree, "Node"):
        package, executable = _keyword(call, "package"), _keyword(call, "executable")
        if isinstance(package, ast.Constant) and isinstance(executable, ast.Constant):
            nodes[(package.value, executable.value)] = call
    return nodes


def _dict_keys(expression: ast.expr | None) -> set[str]:
    """Constant keys of the dict literals inside ``expression`` (a ``parameters=[...]``)."""
    if expression is None:
        return set()
    return {key.value for node in ast.walk(expression) if isinstance(node, ast.Dict)
            for key in node.keys if isinstance(key, ast.Constant)}


def test_real_launch_drivers_get_what_upstream_declares() -> None:
    tree = _tree("real")
    nodes = _nodes(tree)
    assert set(nodes) == {("controller_manager", "spawner"), ("azure_kinect_ros_driver", "node"),
                          ("sqpd_franka_adapter", "gripper_adapter"), ("rviz2", "rviz2")}
    assert "gripper_adapter" in _console_scripts("sqpd_franka_adapter")
    adapter = _dict_keys(_keyword(nodes[("sqpd_franka_adapter", "gripper_adapter")],
                                  "parameters"))
    assert adapter and adapter <= set(ADAPTER_PARAMS["gripper_adapter"]["ros__parameters"])
    camera = nodes[("azure_kinect_ros_driver", "node")]
    assert ast.literal_eval(_keyword(camera, "name")) == "k4a_ros_device_node"
    assert _dict_keys(_keyword(camera, "parameters")) == {"depth_mode"}
    (include,) = _calls(tree, "IncludeLaunchDescription")
    assert _dict_keys(_keyword(include, "launch_arguments")) <= FRANKA_LAUNCH_ARGUMENTS
    assert "franka.launch.py" in ast.unparse(include)
    modes = next(ast.literal_eval(n.value) for n in tree.body if isinstance(n, ast.Assign)
                 and getattr(n.targets[0], "id", "") == "CAMERA_MODES")
    camera_yaml = yaml.safe_load((BRINGUP / "config" / "azure_kinect.yaml").read_text())
    k4a = camera_yaml["k4a_ros_device_node"]["ros__parameters"]
    assert set(k4a) <= K4A_PARAMETERS
    assert k4a["depth_mode"] == modes[0] == ast.literal_eval(
        _keyword(_declared(tree)["camera_mode"], "default_value"))
    assert k4a["point_cloud"] and not k4a["rgb_point_cloud"] and k4a["point_cloud_in_depth_frame"]


def test_fr3_controllers_define_the_arm_controller_push_executor_commands() -> None:
    config = yaml.safe_load((BRINGUP / "config" / "fr3_controllers.yaml").read_text())["/**"]
    manager = config["controller_manager"]["ros__parameters"]
    assert manager["fr3_arm_controller"]["type"] == (
        "joint_trajectory_controller/JointTrajectoryController")
    assert {"joint_state_broadcaster", "franka_robot_state_broadcaster"} <= set(manager)
    arm = config["fr3_arm_controller"]["ros__parameters"]
    joints = list(FrankaArm("fr3").joint_names)
    assert arm["joints"] == joints and set(arm["gains"]) == set(joints)
    assert arm["command_interfaces"] == ["effort"]
    assert all(math.isfinite(g["p"]) and g["p"] > 0 for g in arm["gains"].values())


def test_adapter_parameter_file_lists_what_the_node_declares() -> None:
    source = (SRC / "sqpd_franka_adapter" / "sqpd_franka_adapter" / "gripper_adapter.py")
    declared = {ast.literal_eval(c.args[0]) for c in _calls(ast.parse(source.read_text()),
                                                            "param")}
    assert declared == set(ADAPTER_PARAMS["gripper_adapter"]["ros__parameters"])


# ---------------------------------------------------------------------------- installed files
def test_fastdds_profile_is_the_shipped_one_unless_the_environment_names_one() -> None:
    share = get_package_share_directory("sqpd_bringup")
    variable, path = fastdds_profile(share, {})
    assert variable == "FASTRTPS_DEFAULT_PROFILES_FILE" and Path(path).is_file()
    assert fastdds_profile(share, {variable: "/etc/mine.xml"}) == (variable, "/etc/mine.xml")
    assert os.environ.get(variable) == str(BRINGUP / "config" / "fastdds.xml"), "env.sh sets it"
    root = ET.parse(path).getroot()
    defined = {e.text for e in
               root.iterfind(".//dds:transport_descriptor/dds:transport_id", DDS_NS)}
    used = {e.text for e in root.iterfind(".//dds:userTransports/dds:transport_id", DDS_NS)}
    assert used == defined == {"sqpd_shm", "sqpd_udp"}
    assert root.find(".//dds:participant", DDS_NS).get("is_default_profile") == "true"


def test_udp_only_fastdds_profile_is_the_cell_profile_without_shared_memory() -> None:
    def descriptors(name: str) -> dict[str, dict[str, str]]:
        root = ET.parse(BRINGUP / "config" / name).getroot()
        assert root.find(".//dds:participant", DDS_NS).get("is_default_profile") == "true"
        used = {e.text for e in root.iterfind(".//dds:userTransports/dds:transport_id", DDS_NS)}
        found = {d.findtext("dds:transport_id", namespaces=DDS_NS):
                 {c.tag.split("}")[1]: c.text for c in d}
                 for d in root.iterfind(".//dds:transport_descriptor", DDS_NS)}
        assert set(found) == used
        return found

    cell, udp = descriptors(FASTDDS_PROFILE_FILE), descriptors(FASTDDS_UDP_PROFILE_FILE)
    assert set(udp) == {"sqpd_udp"} and udp["sqpd_udp"].pop("maxInitialPeersRange") == "32"
    assert udp == {"sqpd_udp": cell["sqpd_udp"]}  # the same socket buffers


def test_share_directory_holds_launch_config_and_rviz() -> None:
    share = Path(get_package_share_directory("sqpd_bringup"))
    for relative in ("launch/sim.launch.py", "launch/real.launch.py", "rviz/sqpd.rviz",
                     "config/sqpd_params.yaml", "config/hand_to_camera.example.yaml",
                     "config/azure_kinect.yaml", "config/fr3_controllers.yaml",
                     f"config/{FASTDDS_PROFILE_FILE}", f"config/{FASTDDS_UDP_PROFILE_FILE}"):
        assert (share / relative).is_file(), relative


def test_rviz_config_shows_topics_the_nodes_publish() -> None:
    config = yaml.safe_load((BRINGUP / "rviz" / "sqpd.rviz").read_text())
    displays = config["Visualization Manager"]["Displays"]
    topics = {d["Topic"]["Value"]: d["Class"] for d in displays if "Topic" in d}
    assert topics == {"/sqpd/scene_cloud": "rviz_default_plugins/PointCloud2",
                      "/sqpd/segmented_cloud": "rviz_default_plugins/PointCloud2",
                      "/sqpd/markers": "rviz_default_plugins/MarkerArray",
                      "/sqpd/object_poses": "rviz_default_plugins/PoseArray",
                      "/sim/object_poses": "rviz_default_plugins/PoseArray"}
    nodes = "".join(p.read_text() for p in (SRC / "sqpd_ros" / "sqpd_ros").glob("*.py"))
    for topic in topics:
        assert f'"{topic}"' in nodes, f"no node names {topic}"
    segments = next(d for d in displays if d.get("Topic", {}).get("Value") ==
                    "/sqpd/segmented_cloud")
    assert segments["Channel Name"] == "label"
    assert config["Visualization Manager"]["Global Options"]["Fixed Frame"] == "panda_link0"
