"""The layering rule: sqpd_core never imports rclpy or pybullet (ARCHITECTURE §1).

Two independent checks: a static scan of every import statement in the package source (catches
imports hidden inside functions), and a fresh interpreter that imports every sqpd_core module and
then inspects sys.modules (catches imports pulled in transitively). Both checks are also run
against a deliberately bad package so the test is shown to be able to fail.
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
FORBIDDEN = ("rclpy", "pybullet")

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


def static_violations(package_dir: Path) -> list[str]:
    """``file:line: module`` for every import of a forbidden top-level module under package_dir."""
    found = []
    for path in sorted(package_dir.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            found += [f"{path.name}:{node.lineno}: {name}" for name in names
                      if name.split(".")[0] in FORBIDDEN]
    return found


def runtime_violations(parent: Path, package: str) -> tuple[list[str], list[str]]:
    """Import every module of ``package`` (found under ``parent``) in a fresh interpreter.

    Returns (modules imported, forbidden top-level modules present in sys.modules afterwards).
    """
    out = subprocess.run([sys.executable, "-c", _IMPORT_ALL, str(parent), package],
                         capture_output=True, text=True, check=True, timeout=300)
    report = json.loads(out.stdout.strip().splitlines()[-1])
    return report["modules"], [m for m in FORBIDDEN if m in report["loaded_roots"]]


def test_sqpd_core_source_has_no_forbidden_imports() -> None:
    assert static_violations(REPO / "sqpd_core" / "sqpd_core") == []


def test_importing_all_of_sqpd_core_loads_neither_rclpy_nor_pybullet() -> None:
    modules, forbidden = runtime_violations(REPO / "sqpd_core", "sqpd_core")
    assert len(modules) > 5, f"expected to import the whole package, got only {modules}"
    assert forbidden == []


@pytest.mark.parametrize("bad_line", ["import rclpy", "from pybullet import connect"])
def test_both_checks_catch_a_violation(tmp_path: Path, bad_line: str) -> None:
    package = tmp_path / "badcore"
    (package / "sub").mkdir(parents=True)
    (package / "__init__.py").write_text('"""A package that breaks the layering rule."""\n')
    (package / "sub" / "__init__.py").write_text("")
    (package / "sub" / "leak.py").write_text(f"{bad_line}\n")
    assert static_violations(package) != []
    pytest.importorskip(bad_line.split()[1])  # the runtime check needs the module installed
    _, forbidden = runtime_violations(tmp_path, "badcore")
    assert forbidden == [bad_line.split()[1]]
