"""Point the ROS 2 message wheels' exported CMake targets at this venv's Python and numpy headers.

The ``ros-jazzy-*`` wheels on PyPI were built in a manylinux container whose Python lives in
``/opt/python/cp311-cp311``. Their exported ``*__rosidl_generator_pyExport.cmake`` files list that
container's ``include/python3.11`` and numpy include directories in INTERFACE_INCLUDE_DIRECTORIES,
and CMake refuses to generate a build that links such a target while those paths do not exist.
This script rewrites them, in place, to the running interpreter's own include directories.

It is idempotent: a second run finds nothing to rewrite and changes no file.

Usage: python scripts/fix_ros_wheel_cmake.py [--prefix VENV] [--check]
"""

from __future__ import annotations

import argparse
import re
import sys
import sysconfig
from pathlib import Path

# The manylinux interpreter root baked into the wheels, e.g. /opt/python/cp311-cp311.
_BUILD_PYTHON = re.compile(r"/opt/python/cp3\d+-cp3\d+t?")


def _replacements() -> list[tuple[re.Pattern[str], str]]:
    import numpy  # noqa: PLC0415 - numpy is a dependency of the venv this script repairs

    python_include = sysconfig.get_paths()["include"]
    numpy_include = numpy.get_include()
    root = _BUILD_PYTHON.pattern
    return [
        (re.compile(root + r"/lib/python3\.\d+/site-packages/numpy/_?core/include"), numpy_include),
        (re.compile(root + r"/include/python3\.\d+t?"), python_include),
    ]


def fix_prefix(prefix: Path, *, check_only: bool = False) -> list[Path]:
    """Rewrite the build machine's include paths in every exported CMake file under ``prefix``.

    Returns the files that were (or, with ``check_only``, would be) changed.
    """
    changed = []
    rules = _replacements()
    for path in sorted((prefix / "share").glob("*/cmake/*.cmake")):
        text = path.read_text()
        if not _BUILD_PYTHON.search(text):
            continue
        new = text
        for pattern, target in rules:
            new = pattern.sub(target, new)
        if new != text:
            changed.append(path)
            if not check_only:
                path.write_text(new)
    return changed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--prefix", type=Path, default=Path(sys.prefix),
                        help="venv whose share/*/cmake files to fix (default: the running one)")
    parser.add_argument("--check", action="store_true",
                        help="only report files that still need fixing; exit 1 if any")
    args = parser.parse_args(argv)
    changed = fix_prefix(args.prefix, check_only=args.check)
    verb = "needs fixing" if args.check else "fixed"
    for path in changed:
        print(f"{verb}: {path.relative_to(args.prefix)}")
    print(f"{len(changed)} CMake export file(s) {verb} under {args.prefix}")
    return 1 if (args.check and changed) else 0


if __name__ == "__main__":
    sys.exit(main())
