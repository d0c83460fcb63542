"""Where a result came from, and writing it so that a crash never leaves half a file.

Every command that writes a result JSON (``sqpd train dynamics``, ``sqpd eval dynamics``,
``sqpd eval equivariance``, ``sqpd plot-dataset``, ``sqpd generate``, ``sqpd bench``) stores
:func:`run_record` under the key ``"provenance"`` and writes the file with
:func:`write_json_atomic`.

Every file a command produces (result JSON, push tuple ``.npz``, checkpoint ``.pt``, figure
``.png``, generation markers) is written through :func:`atomic_output`: into a hidden temporary
file next to it, flushed to disk, then renamed over the final name. A process killed at any
moment (``kill -9``) leaves either the old file or the whole new one, plus at most one
temporary (``.<name>.<random>.tmp``) that :func:`remove_stale_temporaries` deletes on resume.
"""

from __future__ import annotations

import hashlib
import json
import os
import shlex
import subprocess
import sys
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

__all__ = ["TEMPORARY_SUFFIX", "atomic_output", "command_line", "git_commit", "git_dirty",
           "remove_stale_temporaries", "run_record", "save_figure", "sha256_file", "utc_now",
           "write_json_atomic"]

#: Suffix of the temporaries of :func:`atomic_output` (never a data suffix such as ``.npz``, so
#: a directory listing by suffix never sees a half-written file).
TEMPORARY_SUFFIX = ".tmp"

_SOURCE = Path(__file__).resolve().parent  # the checkout this code runs from


def command_line() -> str:
    """The command line of this process, program name first (``sqpd eval dynamics ...``)."""
    return shlex.join([Path(sys.argv[0]).name, *sys.argv[1:]])


def _git_dir(directory: Path) -> Path | None:
    """The git directory of a checkout root (``.git`` or a worktree's ``gitdir:`` target)."""
    git = directory / ".git"
    if git.is_file():  # a worktree or submodule: "gitdir: <path>"
        text = git.read_text().strip()
        git = (directory / text.removeprefix("gitdir:").strip()).resolve()
    return git if git.is_dir() else None


def _resolve_ref(git: Path, ref: str) -> str | None:
    """Commit a ref (``refs/heads/main``) points to, loose or packed."""
    commondir = git / "commondir"
    common = git / commondir.read_text().strip() if commondir.is_file() else git
    for root in (git, common):
        if (root / ref).is_file():
            return (root / ref).read_text().strip()
    packed = common / "packed-refs"
    if packed.is_file():
        for line in packed.read_text().splitlines():
            if line.endswith(f" {ref}"):
                return line.split()[0]
    return None


def git_commit(start: Path = _SOURCE) -> str | None:
    """Commit checked out in the git checkout containing ``start``, read from ``.git`` (no git
    binary needed); None outside a checkout or if HEAD cannot be resolved."""
    for directory in (start, *start.parents):
        git = _git_dir(directory)
        if git is None:
            continue
        head = (git / "HEAD").read_text().strip()
        if not head.startswith("ref:"):
            return head  # detached HEAD
        return _resolve_ref(git, head.removeprefix("ref:").strip())
    return None


def git_dirty(start: Path = _SOURCE) -> bool | None:
    """Whether tracked files of the checkout containing ``start`` differ from its commit
    (``git status``); None where that cannot be told (no git binary, not a checkout)."""
    try:
        status = subprocess.run(
            ["git", "-C", str(start), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True, text=True, timeout=30, check=False)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return bool(status.stdout.strip()) if status.returncode == 0 else None


def utc_now() -> str:
    """The current UTC time, ISO 8601 to the second (``2026-12-13T16:53:49+00:00``)."""
    return datetime.now(UTC).isoformat(timespec="seconds")


def sha256_file(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def run_record(
    *,
    data: Mapping[str, str | Path],
    seed: int | None,
    checkpoints: Mapping[str, str | Path] | None = None,
    command: str | None = None,
) -> dict[str, Any]:
    """The provenance of one result.

    Args:
        data: the data directories the result was made from (or, for a generator, written to),
            by role, e.g. ``{"split": Path("tests/data/push_small")}``; may be empty.
        seed: the seed of the run, None where none applies.
        checkpoints: the model files read, by model name; each is hashed.
        command: the command line (default: :func:`command_line`).

    Returns:
        ``{"command", "cwd", "git_commit", "git_dirty", "date" (UTC, ISO 8601), "seed",
        "data": {role: absolute path}, "checkpoints": {name: {"path" (absolute), "sha256"}}}``.
    """
    return {
        "command": command if command is not None else command_line(),
        "cwd": str(Path.cwd()),
        "git_commit": git_commit(),
        "git_dirty": git_dirty(),
        "date": utc_now(),
        "seed": seed,
        "data": {role: str(Path(path).resolve()) for role, path in data.items()},
        "checkpoints": {name: {"path": str(Path(path).resolve()), "sha256": sha256_file(path)}
                        for name, path in (checkpoints or {}).items()},
    }


@contextmanager
def atomic_output(path: str | Path) -> Iterator[Path]:
    """Write a file so that a crash never leaves half of it at ``path``.

    Yields a temporary path in the same directory (``.<name>.<random>.tmp``, mode 0644) for the
    caller to write the whole file to (``torch.save``, ``savefig(..., format=...)``, a zip
    archive); when the block ends, the file is flushed to disk and renamed over ``path``, which
    is therefore either the old file or the whole new one. If the block raises, the temporary is
    removed and ``path`` is untouched. Parent directories are created.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.",
                                suffix=TEMPORARY_SUFFIX)
    tmp = Path(name)
    try:
        os.fchmod(fd, 0o644)  # mkstemp's 0o600 would survive the rename
        os.close(fd)
        yield tmp
        with tmp.open("rb+") as stream:
            os.fsync(stream.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def remove_stale_temporaries(directory: str | Path) -> list[Path]:
    """Delete the temporaries that a killed :func:`atomic_output` left in ``directory`` (call it
    only where no other process is writing there); returns the paths removed."""
    stale = sorted(Path(directory).glob(f".*{TEMPORARY_SUFFIX}"))
    for path in stale:
        path.unlink(missing_ok=True)
    return stale


def save_figure(figure: Any, path: str | Path, **options: Any) -> Path:
    """Save a matplotlib figure with :func:`atomic_output`, in the format its suffix names
    (``.png``, ``.pdf``, ...); ``options`` go to ``savefig`` (e.g. ``dpi``). Returns ``path``."""
    path = Path(path)
    with atomic_output(path) as tmp:
        figure.savefig(tmp, format=path.suffix.lstrip(".").lower(), **options)
    return path


def write_json_atomic(path: Path, data: Mapping[str, Any]) -> Path:
    """Write ``data`` as indented JSON with :func:`atomic_output`, so ``path`` is either the old
    file or the whole new one. Parent directories are created. Returns ``path``."""
    with atomic_output(path) as tmp, tmp.open("w") as stream:
        json.dump(data, stream, indent=2)
        stream.write("\n")
    return Path(path)
