"""The ``sqpd`` command line: every (sub)command has ``--help``; a bad setting is one line."""

from __future__ import annotations

import argparse

import pytest

from sqpd_core.cli import build_parser, main


def _commands(parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()):
    """Every command path of ``parser`` (("eval", "finetune"), ...), leaves and groups."""
    for action in parser._actions:  # argparse has no public walk over its subparsers
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield (*prefix, name)
                yield from _commands(sub, (*prefix, name))


def test_every_command_has_help(capsys: pytest.CaptureFixture[str]) -> None:
    paths = list(_commands(build_parser()))
    for required in (("generate",), ("train", "dynamics"), ("eval", "finetune"),
                     ("dataset", "from-bag"), ("record",), ("task",), ("demo",), ("bench",)):
        assert required in paths
    for path in paths:
        with pytest.raises(SystemExit) as exited:
            build_parser().parse_args([*path, "--help"])
        assert exited.value.code == 0, path
        assert "usage: sqpd " + " ".join(path) in capsys.readouterr().out


def test_a_refused_setting_is_one_line_and_status_2(tmp_path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    status = main(["eval", "finetune", "--recorded", str(tmp_path), "--test", str(tmp_path),
                   "--out", str(tmp_path / "run"), "--json", str(tmp_path / "f.json"),
                   "--pushes", "50,25"])
    err = capsys.readouterr().err
    assert status == 2
    assert err.strip().splitlines() == [
        "sqpd eval: error: pushes: expected increasing sizes >= 1, got (50, 25)"]
    assert not (tmp_path / "f.json").exists()
