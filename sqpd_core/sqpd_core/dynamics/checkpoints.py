"""The checkpoints shipped with sqpd_core (trained by ``sqpd train dynamics`` on our own data).

Each ``sqpd_core/assets/<model>_dynamics.pt`` carries its config, normalisation and provenance
(the exact command, seed, data directories and commit); ``sqpd_core/assets/README.md`` gives the
commands that made them.
"""

from __future__ import annotations

from pathlib import Path

ASSETS = Path(__file__).resolve().parents[1] / "assets"  # sqpd_core/sqpd_core/assets


def shipped_checkpoint(model: str) -> Path:
    """Path of the shipped checkpoint of ``model`` ('sqpdnet' or 'mlp'); raises if absent."""
    path = ASSETS / f"{model}_dynamics.pt"
    if not path.is_file():
        raise FileNotFoundError(f"no shipped checkpoint for {model!r} at {path}; train one with "
                                "`sqpd train dynamics` and pass it as the `checkpoint` parameter")
    return path
