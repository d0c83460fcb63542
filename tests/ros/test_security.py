"""DDS security settings are enforced at start: with ROS_SECURITY_ENABLE=true and the Enforce
strategy, a node whose enclave is missing from the keystore does not start, and says why in one
line. (Encrypted, authenticated traffic itself needs Fast DDS built with its security plugins:
the pip wheels' Fast DDS is not, so that part runs only on a full ROS install; see the README.)
"""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.ros


def test_a_node_without_its_enclave_does_not_start_under_enforced_security(
        launch, tmp_path, monkeypatch) -> None:
    keystore = tmp_path / "keystore"
    keystore.mkdir()
    monkeypatch.setenv("ROS_SECURITY_ENABLE", "true")
    monkeypatch.setenv("ROS_SECURITY_STRATEGY", "Enforce")
    monkeypatch.setenv("ROS_SECURITY_KEYSTORE", str(keystore))
    proc = launch("push_executor")
    assert proc.wait(60.0) != 0, proc.log()
    log = proc.log()
    lines = [line for line in log.splitlines() if "SECURITY ERROR" in line]
    assert lines and "rcl refused to start" in lines[-1], log
    assert "Traceback" not in log, log
