"""The dynamics server on one "host", its client on another: two network namespaces on this
machine joined by a veth pair (made here, torn down after), each with its own interfaces, so
DDS discovery and traffic cross a real (virtual) link as between a GPU host and the robot PC.

Settings on both sides: the same ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET (not the
tests' LOCALHOST) and ROS_STATIC_PEERS naming the other host's address (unicast discovery,
what hosts whose multicast does not reach each other need). The test prints the round trip
across next to the same-namespace one.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros

PEER = Path(__file__).parent / "peers" / "predict_timing.py"
SERVER_IP, CLIENT_IP = "10.77.0.1", "10.77.0.2"
CALLS = 20


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)


@pytest.fixture
def namespaces() -> Iterator[tuple[str, str]]:
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("network namespaces need root and iproute2")
    server, client = f"sqpd_srv_{os.getpid()}", f"sqpd_cli_{os.getpid()}"
    veth = (f"vs{os.getpid() % 100000}", f"vc{os.getpid() % 100000}")
    made = _ip("netns", "add", server)
    if made.returncode != 0:
        pytest.skip(f"cannot make a network namespace here: {made.stderr.strip()}")
    try:
        steps = [("netns", "add", client),
                 ("link", "add", veth[0], "type", "veth", "peer", "name", veth[1]),
                 ("link", "set", veth[0], "netns", server),
                 ("link", "set", veth[1], "netns", client)]
        for ns, dev, addr in ((server, veth[0], SERVER_IP), (client, veth[1], CLIENT_IP)):
            steps += [("-n", ns, "addr", "add", f"{addr}/24", "dev", dev),
                      ("-n", ns, "link", "set", dev, "up"), ("-n", ns, "link", "set", "lo", "up"),
                      ("-n", ns, "route", "add", "224.0.0.0/4", "dev", dev)]
        for step in steps:
            done = _ip(*step)
            assert done.returncode == 0, f"ip {' '.join(step)}: {done.stderr}"
        yield server, client
    finally:
        _ip("netns", "del", client)
        _ip("netns", "del", server)


def _env(peer: str) -> list[str]:
    return ["env", f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}",
            "ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET", f"ROS_STATIC_PEERS={peer}"]


def _timing(namespace: str, peer: str) -> dict:
    run = subprocess.run(["ip", "netns", "exec", namespace, *_env(peer), sys.executable,
                          str(PEER), "--calls", str(CALLS), "--wait", "120"],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout + run.stderr
    return json.loads(run.stdout.strip().splitlines()[-1])


def test_dynamics_server_answers_a_client_in_another_network_namespace(namespaces,
                                                                       tmp_path) -> None:
    server_ns, client_ns = namespaces
    server_exe = shutil.which("dynamics_server")
    assert server_exe is not None
    log = (tmp_path / "dynamics_server.log").open("w")
    server = subprocess.Popen(["ip", "netns", "exec", server_ns, *_env(CLIENT_IP), server_exe,
                               "--ros-args", "-p", "num_threads:=1"], stdout=log,
                              stderr=subprocess.STDOUT, start_new_session=True)
    try:
        across = _timing(client_ns, SERVER_IP)
        same = _timing(server_ns, CLIENT_IP)
    finally:
        server.terminate()
        server.wait(30)
    print(f"two namespaces: {across['answered']}/{CALLS} answered across the veth link, p50 "
          f"{across['p50_ms']:.1f} ms, p99 {across['p99_ms']:.1f} ms; same namespace p50 "
          f"{same['p50_ms']:.1f} ms, p99 {same['p99_ms']:.1f} ms")
    assert across["answered"] == CALLS and across["lost"] == 0, across
    assert same["answered"] == CALLS, same
