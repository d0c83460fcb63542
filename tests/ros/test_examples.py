"""The examples (examples/README.md, ros2_ws/src/sqpd_ros/examples/) against a real
dynamics_server process (shipped SQPD-Net), over real Fast DDS.

* predict_push_client.py prints one line per push, pushes into the box move the box, and a
  request the server refuses or a missing server end it with status 1 and the reason;
* the ``ros2 service call`` line of examples/README.md: its YAML request (filled into the
  message field by field, as ros2cli's set_message_fields does; ros2cli is not on pip machines)
  is answered with success, and the pushed box moves along the push.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from sqpd_interfaces.srv import PredictPush

pytestmark = pytest.mark.ros
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
#: The client lives in the ROS layer (only ros2_ws/src imports rclpy); examples/ documents it.
CLIENT = Path(__file__).resolve().parents[2] / "ros2_ws" / "src" / "sqpd_ros" / "examples" \
    / "predict_push_client.py"
LINE = re.compile(r"push (\d+) yaw\s+([+-][\d.]+) deg -> object 0 at \(([+-][\d.]+), "
                  r"([+-][\d.]+)\) m, moved\s+([\d.]+) cm  object 1 at .* moved\s+([\d.]+) cm")


def _client(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(CLIENT), *args], capture_output=True, text=True,
                          timeout=timeout, check=False)


@pytest.fixture
def server(launch, ros):
    proc = launch("dynamics_server", "--ros-args", "-p", "num_threads:=1")
    client = ros.node.create_client(PredictPush, "/sqpd/predict_push")
    assert ros.spin_until(client.service_is_ready, 60.0), proc.log()
    return proc


def test_client_and_readme_service_call(server, ros) -> None:
    result = _client("--pushes", "6")
    assert result.returncode == 0, result.stdout + result.stderr + server.log()
    lines = [LINE.fullmatch(line) for line in result.stdout.splitlines()[1:]]
    assert all(lines) and len(lines) == 6, result.stdout
    assert result.stdout.startswith("6 pushes x 2 objects predicted in ")
    box_moved = [float(m.group(5)) for m in lines]
    # Every push starts 8 cm from the box centre and sweeps 10 cm through it.
    assert min(box_moved) > 1.0, result.stdout
    assert [int(m.group(1)) for m in lines] == list(range(6))

    # The same server (one start keeps the test short): a refusal, a wrong service name,
    # then the README's ros2 service call request.
    refused = _client("--pushes", "30000")  # K * H above the server's max_action_rows
    assert refused.returncode == 1
    assert refused.stderr.startswith("refused: "), refused.stderr
    missing = _client("--service", "/sqpd/no_such_service", "--timeout", "2")
    assert missing.returncode == 1
    assert "/sqpd/no_such_service is not available" in missing.stderr
    _check_readme_service_call(ros)


def _fill(message, values: dict):
    """Set ``message``'s fields from a YAML mapping (nested messages and lists of them); a key
    that is not a field fails, as in ros2cli."""
    fields = message.get_fields_and_field_types()
    for key, value in values.items():
        assert key in fields, f"{type(message).__name__} has no field {key!r}"
        current = getattr(message, key)
        if isinstance(value, dict):
            _fill(current, value)
        elif isinstance(value, list) and value and isinstance(value[0], dict):
            element = fields[key][len("sequence<"):-1].split("/")[-1]
            module = __import__(fields[key][len("sequence<"):].split("/")[0] + ".msg",
                                fromlist=[element])
            setattr(message, key, [_fill(getattr(module, element)(), v) for v in value])
        else:
            setattr(message, key, type(current)(value) if isinstance(current, float) else value)
    return message


def _check_readme_service_call(ros) -> None:
    text = (EXAMPLES / "README.md").read_text()
    service, srv_type, payload = re.search(
        r'ros2 service call (\S+) (\S+) "(.*)"', text).groups()
    assert (service, srv_type) == ("/sqpd/predict_push", "sqpd_interfaces/srv/PredictPush")
    request = _fill(PredictPush.Request(), yaml.safe_load(payload))
    client = ros.node.create_client(PredictPush, service)
    assert ros.spin_until(client.service_is_ready, 60.0)
    answer = ros.call(client, request)
    assert answer.success, answer.message
    assert (answer.num_sequences, answer.horizon, answer.num_objects) == (1, 1, 1)
    before = np.array([request.objects[0].pose.position.x, request.objects[0].pose.position.y])
    after = np.asarray(answer.poses)[:2]
    assert after[0] - before[0] > 0.01 and abs(after[1] - before[1]) < after[0] - before[0]
