"""The package.xml manifests declare what their packages use, so rosdep resolves them.

* ament_python packages: every top-level module imported anywhere in the package's Python (an
  AST scan, imports inside functions included; setup.py, which colcon runs, excluded) is a
  declared dependency (a ROS package of that name, or its rosdep key from ROSDEP_KEYS), or is
  pip-only (PIP_ONLY) and then named in the manifest's pip-only comment; every package a launch
  file starts (``package="..."``) is a dependency too; and every declared dependency is used.
* sqpd_interfaces: every package whose types the msg/srv/action files use is a ``<depend>`` and
  in rosidl_generate_interfaces' DEPENDENCIES, and action files bring action_msgs and
  service_msgs (rosidl_generate_interfaces refuses to build actions without them).
"""

from __future__ import annotations

import ast
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2] / "ros2_ws" / "src"
#: Imported module -> rosdep key, where the key is not the module's own name.
ROSDEP_KEYS = {"numpy": "python3-numpy", "yaml": "python3-yaml", "tqdm": "python3-tqdm",
               "scipy": "python3-scipy", "matplotlib": "python3-matplotlib"}
#: Modules that come from pip only (requirements/python.txt); rosdep has no key for them.
PIP_ONLY = {"sqpd_core", "sim_bridge", "torch", "pybullet", "open3d", "pinocchio", "rerun",
            "selenium", "rosbags"}
#: Dependency tags that are installed at run time.
RUN_TAGS = ("depend", "exec_depend")


def _manifest(package: str) -> tuple[ET.Element, str]:
    path = SRC / package / "package.xml"
    return ET.parse(path).getroot(), path.read_text()


def _declared(root: ET.Element, tags: tuple[str, ...] = RUN_TAGS) -> set[str]:
    return {e.text.strip() for tag in tags for e in root.iter(tag)}


def _pip_comment(text: str) -> str:
    """The manifest's XML comments, joined (where the pip-only dependencies are stated)."""
    return " ".join(re.findall(r"<!--(.*?)-->", text, flags=re.S))


def _python_files(package: str) -> list[Path]:
    return [p for p in sorted((SRC / package).rglob("*.py")) if p.name != "setup.py"]


def _imports(path: Path) -> set[str]:
    """Top-level names of every absolute import in one file."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


def _launched_packages(path: Path) -> set[str]:
    """Packages named by ``package="..."`` keywords in a (launch) file."""
    return {kw.value.value for node in ast.walk(ast.parse(path.read_text()))
            if isinstance(node, ast.Call) for kw in node.keywords
            if kw.arg == "package" and isinstance(kw.value, ast.Constant)}


def _python_packages() -> list[str]:
    return sorted(p.parent.name for p in SRC.glob("*/package.xml")
                  if _manifest(p.parent.name)[0].findtext("export/build_type") == "ament_python")


@pytest.mark.parametrize("package", _python_packages())
def test_python_package_declares_what_it_imports(package: str) -> None:
    root, text = _manifest(package)
    declared = _declared(root)
    files = _python_files(package)
    assert files, f"no Python files found for {package}"
    imported = set().union(*map(_imports, files)) - set(sys.stdlib_module_names) - {package}
    launched = set().union(*map(_launched_packages, files))

    pip_only = imported & PIP_ONLY
    needed = {ROSDEP_KEYS.get(name, name) for name in imported - pip_only} | launched
    assert needed - declared == set(), f"{package}/package.xml lacks these dependencies"
    assert declared - needed == set(), f"{package}/package.xml declares unused dependencies"
    comment = _pip_comment(text)
    assert {name for name in pip_only if name not in comment} == set(), (
        f"{package}/package.xml must name its pip-only dependencies in a comment")
    if pip_only:
        assert "requirements/python.txt" in comment


def test_interfaces_declare_the_packages_their_types_use() -> None:
    root, _ = _manifest("sqpd_interfaces")
    declared = _declared(root, ("depend",))
    pkg = SRC / "sqpd_interfaces"
    files = sorted(pkg.glob("msg/*.msg")) + sorted(pkg.glob("srv/*.srv")) + sorted(
        pkg.glob("action/*.action"))
    used = {m.group(1) for f in files for line in f.read_text().splitlines()
            for m in [re.match(r"\s*([a-z][a-z0-9_]*)/[A-Z]\w*", line)] if m}
    cmake = (pkg / "CMakeLists.txt").read_text()
    dependencies = set(re.search(r"DEPENDENCIES([^)]*)\)", cmake).group(1).split())
    assert used - declared == set(), "types of these packages are used but not <depend>ed"
    assert used - dependencies == set(), "missing from rosidl_generate_interfaces DEPENDENCIES"
    assert dependencies - declared == set(), "DEPENDENCIES not declared in package.xml"
    if any(f.suffix == ".action" for f in files):
        assert {"action_msgs", "service_msgs"} <= declared
    if any(f.suffix == ".srv" for f in files):
        assert "service_msgs" in declared
