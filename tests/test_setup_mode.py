"""scripts/setup.sh chooses where ROS 2 comes from: the pip wheels, or a sourced full install.

``scripts/setup.sh --mode`` prints the choice and exits before touching anything. A "full
install" here is a real rclpy outside the venv: the venv's own site-packages reached through a
link from a temporary directory (PYTHONPATH), imported by the system python3, which is what
sourcing /opt/ros/jazzy/setup.bash does with that install's rclpy.
"""

from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SETUP = ROOT / "scripts" / "setup.sh"
VENV = ROOT / ".venv"
#: The variables a sourced ROS install sets that the choice reads (cleared for each case).
ROS_VARIABLES = ("ROS_DISTRO", "PYTHONPATH", "PYTHON", "VIRTUAL_ENV")


def _setup(*args: str, **env: str) -> subprocess.CompletedProcess:
    base = {k: v for k, v in os.environ.items() if k not in ROS_VARIABLES}
    return subprocess.run(["bash", str(SETUP), *args], env={**base, **env}, capture_output=True,
                          text=True, timeout=60, check=False)


@pytest.fixture
def outside_rclpy(tmp_path: Path) -> Path:
    """A directory outside the venv from which the system python3 imports a real rclpy."""
    site = Path(sysconfig.get_paths()["purelib"])
    assert (site / "rclpy" / "__init__.py").is_file(), "tests need the venv's rclpy"
    link = tmp_path / "site-packages"
    link.symlink_to(site)
    return link


def test_no_sourced_ros_means_the_wheels() -> None:
    result = _setup("--mode")
    assert (result.returncode, result.stdout.strip()) == (0, "wheels"), result.stderr


def test_another_distro_is_refused() -> None:
    result = _setup("--mode", ROS_DISTRO="humble")
    assert result.returncode == 1
    assert "sourced ROS 2 humble" in result.stderr and "needs Jazzy" in result.stderr


def test_sourced_jazzy_means_the_system_install(outside_rclpy: Path) -> None:
    result = _setup("--mode", ROS_DISTRO="jazzy", PYTHONPATH=str(outside_rclpy),
                    PYTHON=sys.executable)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == f"system:{outside_rclpy / 'rclpy' / '__init__.py'}"


def test_jazzy_without_rclpy_or_with_the_venvs_rclpy_is_refused() -> None:
    python = "/usr/bin/python3"
    missing = _setup("--mode", ROS_DISTRO="jazzy", PYTHON=python)
    assert missing.returncode == 1 and f"{python} cannot import rclpy" in missing.stderr
    venv = _setup("--mode", ROS_DISTRO="jazzy", PYTHON=str(VENV / "bin" / "python"))
    assert venv.returncode == 1 and f"rclpy comes from {VENV}" in venv.stderr


def test_a_wheel_venv_is_not_reused_for_a_system_install(outside_rclpy: Path) -> None:
    """This checkout's .venv holds the wheels: a system-install run stops before any step."""
    assert not (VENV / ".sqpd-ros-mode").exists(), "this checkout's venv should be a wheel venv"
    result = _setup(ROS_DISTRO="jazzy", PYTHONPATH=str(outside_rclpy), PYTHON=sys.executable)
    assert result.returncode == 1
    assert "was made for ROS 2 from 'wheels', this shell has 'system'" in result.stderr
    assert "[setup]" not in result.stdout  # no step ran
