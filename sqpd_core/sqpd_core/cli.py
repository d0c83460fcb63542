"""The ``sqpd`` command: one entry point, subcommands contributed by the installed packages.

Each package registers its subcommands under the ``sqpd.commands`` entry-point group, as a
function ``register(subparsers)`` that adds its parser and sets ``func`` (called with the parsed
arguments; its return value is the exit code). This keeps sqpd_core free of sim_bridge imports:
``sqpd generate`` comes from sim_bridge, ``sqpd train`` / ``sqpd eval`` from sqpd_core.
"""

from __future__ import annotations

import argparse
import sys
from importlib.metadata import entry_points

ENTRY_POINT_GROUP = "sqpd.commands"
#: Exit status of a command ended by an interrupt (128 + SIGINT, what a shell reports).
EXIT_INTERRUPTED = 130


def build_parser() -> argparse.ArgumentParser:
    """The full ``sqpd`` parser with every installed subcommand."""
    parser = argparse.ArgumentParser(
        prog="sqpd",
        description="SQPD cell: generate data, train and evaluate models, run tasks, benchmark.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for entry in sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
        entry.load()(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one subcommand; its exit code. A ``ValueError`` (what every validated config raises
    on a bad setting) becomes one line on stderr and exit status 2, as argparse's own errors;
    an interrupt (Ctrl-C, or SIGTERM where the command turns it into one) one line and 130,
    the shell's status for SIGINT, once the command's own clean-up ran."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ValueError as error:
        print(f"sqpd {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"sqpd {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
