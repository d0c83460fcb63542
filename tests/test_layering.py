"""The layering rules of docs/ARCHITECTURE.md ("Layers"), checked on the source and at import time.

- ``rclpy`` is imported only under ``ros2_ws/src`` (the ROS layer);
- ``pybullet`` is imported only under ``sim_bridge`` (the simulated cell);
- ``sqpd_core`` imports neither.

Two independent checks: a static scan of every import statement (catches imports hidden inside
functions), and a fresh interpreter that imports every module of a package and then inspects
``sys.modules`` (catches imports pulled in transitively). Both checks are also run against
deliberately bad packages, so the test is shown to be able to fail. Tests themselves may import
anything, so ``tests/`` is not scanned.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

#: Source trees of the project and the top-level modules each may NOT import.
RULES: dict[str, tuple[str, ...]] = {
    "sqpd_core": ("rclpy", "pybullet", "pybullet_utils", "pybullet_data"),
    "sim_bridge": ("rclpy",),
    "ros2_ws/src": ("pybullet", "pybullet_utils", "pybullet_data"),
    "scripts": ("rclpy", "pybullet", "pybullet_utils", "pybullet_data"),
}

_IMPORT_ALL = textwrap.dedent(
    """
    import importlib, json, pkgutil, sys
    sys.path.insert(0, sys.argv[1])
    package = importlib.import_module(sys.argv[2])
    names = [package.__name__]
    for info in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
        importlib.import_module(info.name)
        names.append(info.name)
    roots = {name.split(".")[0] for name in sys.modules}
    print(json.dumps({"modules": names, "loaded_roots": sorted(roots)}))
    """
)


def imported_modules(path: Path) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import statement in one Python file."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.lineno, node.module))
    return found


def static_violations(tree: Path, forbidden: tuple[str, ...]) -> list[str]:
    """``file:line: module`` for every import of a forbidden top-level module under ``tree``."""
    return [f"{path.relative_to(tree)}:{line}: {name}"
            for path in sorted(tree.rglob("*.py"))
            for line, name in imported_modules(path)
            if name.split(".")[0] in forbidden]


def runtime_violations(parent: Path, package: str,
                       forbidden: tuple[str, ...]) -> tuple[list[str], list[str]]:
    """Import every module of ``package`` (found under ``parent``) in a fresh interpreter.

    Returns (modules imported, forbidden top-level modules present in sys.modules afterwards).
    """
    out = subprocess.run([sys.executable, "-c", _IMPORT_ALL, str(parent), package],
                         capture_output=True, text=True, check=True, timeout=300)
    report = json.loads(out.stdout.strip().splitlines()[-1])
    return report["modules"], [m for m in forbidden if m in report["loaded_roots"]]


@pytest.mark.parametrize("tree", sorted(RULES))
def test_source_tree_has_no_forbidden_imports(tree: str) -> None:
    assert (REPO / tree).is_dir(), f"{tree} is gone: update RULES"
    assert static_violations(REPO / tree, RULES[tree]) == []


@pytest.mark.parametrize("package", ["sqpd_core", "sim_bridge"])
def test_importing_a_whole_library_loads_no_forbidden_module(package: str) -> None:
    modules, forbidden = runtime_violations(REPO / package, package, RULES[package])
    assert len(modules) > 5, f"expected to import the whole package, got only {modules}"
    assert forbidden == []


def test_every_python_file_outside_tests_is_under_a_rule() -> None:
    """A new top-level source folder must get a rule, not slip past the scan.

    Only files git tracks count: tool output (``.venv``, colcon's build trees, mutmut's copies)
    is not the project's source.
    """
    tracked = subprocess.run(["git", "ls-files", "*.py"], cwd=REPO, capture_output=True,
                             text=True, check=True).stdout.split()
    assert tracked, "git ls-files found no Python files"
    stray = [p for p in tracked if not p.startswith("tests/")
             and not any(p.startswith(f"{tree}/") for tree in RULES)]
    assert stray == [], f"Python files outside every layering rule: {stray}"


def _bad_package(root: Path, name: str, line: str, *, inside_function: bool = False) -> None:
    (root / name / "sub").mkdir(parents=True)
    (root / name / "__init__.py").write_text('"""A package that breaks a layering rule."""\n')
    (root / name / "sub" / "__init__.py").write_text("")
    source = f"def hidden():\n    {line}\n" if inside_function else f"{line}\n"
    (root / name / "sub" / "leak.py").write_text(source)


@pytest.mark.parametrize(("tree", "bad_line"), [
    ("sqpd_core", "import rclpy"),
    ("sqpd_core", "from pybullet import connect"),
    ("sim_bridge", "import rclpy"),
    ("sim_bridge", "from rclpy.node import Node"),
    ("ros2_ws/src", "import pybullet"),
])
def test_both_checks_catch_a_violation(tmp_path: Path, tree: str, bad_line: str) -> None:
    """``import rclpy`` put into a sim_bridge module (and the like) is reported by both checks."""
    _bad_package(tmp_path, "badpkg", bad_line)
    _bad_package(tmp_path, "baddef", bad_line, inside_function=True)
    module = bad_line.split()[1].split(".")[0]
    expected = [f"sub/leak.py:1: {bad_line.split()[1]}"]
    assert static_violations(tmp_path / "badpkg", RULES[tree]) == expected
    assert static_violations(tmp_path / "baddef", RULES[tree]) != []
    _, forbidden = runtime_violations(tmp_path, "badpkg", RULES[tree])
    assert forbidden == [module]


def test_a_leak_into_the_real_sim_bridge_tree_is_caught(tmp_path: Path) -> None:
    """The rule applied to a copy of the real sim_bridge with one ``import rclpy`` added."""
    import shutil

    copy = tmp_path / "sim_bridge"
    shutil.copytree(REPO / "sim_bridge" / "sim_bridge", copy)
    push = copy / "push.py"
    push.write_text(push.read_text() + "\nimport rclpy  # noqa\n")
    assert static_violations(copy, RULES["sim_bridge"]) == [
        f"push.py:{len(push.read_text().splitlines())}: rclpy"]
