"""The one door to PyBullet: its modules and DIRECT clients, without PyBullet's native prints.

PyBullet's C code prints a banner (``pybullet build time: ...``) when the module is imported and
``argv[0]=`` on every connect, straight to file descriptors 1 and 2, where Python-level
redirection (``contextlib.redirect_stdout``) cannot catch it. :func:`native_output_silenced`
points fds 1 and 2 at ``/dev/null`` for the length of a block. This module imports ``pybullet``,
``pybullet_data`` and ``BulletClient`` inside such a block, and :func:`connect_direct` opens a
client inside one, so every other module imports PyBullet from here::

    from sim_bridge.quiet import connect_direct, pybullet

    client = connect_direct()  # a BulletClient in DIRECT mode, connected silently

Thread safety: the redirection is process-wide. Blocks are serialised by a lock (re-entrant, so
blocks nest), which keeps the saved descriptors consistent; output that *another* thread writes
to fds 1/2 while a block is open is lost too. Blocks are short (an import, a connect), so that is
a few milliseconds at scene set-up.
"""

from __future__ import annotations

import ctypes
import os
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["BulletClient", "connect_direct", "native_output_silenced", "pybullet", "pybullet_data"]

#: Serialises the fd swaps of :func:`native_output_silenced` (fds 1 and 2 are process-wide).
_FD_LOCK = threading.RLock()


def _flush_all() -> None:
    """Flush Python's stdout/stderr and every C stdio stream (printf output still buffered)."""
    for stream in (sys.stdout, sys.stderr):
        if stream is not None:
            stream.flush()
    ctypes.CDLL(None).fflush(None)


@contextmanager
def native_output_silenced() -> Iterator[None]:
    """Send everything written to fds 1 and 2 inside the block to ``/dev/null``.

    Output written before the block is flushed to the real stdout/stderr first; output buffered
    by the block (Python or C stdio) is flushed into ``/dev/null`` before the descriptors are
    restored, so none of it surfaces later.
    """
    with _FD_LOCK:
        _flush_all()
        saved = (os.dup(1), os.dup(2))
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, 1)
            os.dup2(devnull, 2)
            yield
        finally:
            _flush_all()
            for fd, copy in zip((1, 2), saved, strict=True):
                os.dup2(copy, fd)
                os.close(copy)
            os.close(devnull)


with native_output_silenced():
    import pybullet
    import pybullet_data
    from pybullet_utils.bullet_client import BulletClient


def connect_direct() -> BulletClient:
    """A new PyBullet client in DIRECT mode (no GUI, no server), connected silently."""
    with native_output_silenced():
        return BulletClient(connection_mode=pybullet.DIRECT)
