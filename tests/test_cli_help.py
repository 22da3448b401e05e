"""Help texts read as written: no doubled percent signs, every option explained."""

from __future__ import annotations

import argparse

import pytest

from kinesync.cli import build_parser, main


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    return dict(sub.choices)


@pytest.mark.parametrize("name", sorted(_subcommands()))
def test_help_has_no_doubled_percent(name, capsys):
    with pytest.raises(SystemExit):
        main([name, "--help"])
    out = capsys.readouterr().out
    assert "%%" not in out


@pytest.mark.parametrize("name", sorted(_subcommands()))
def test_every_option_has_help(name):
    """argparse prints an option without help as a bare flag; a user learns nothing."""
    for action in _subcommands()[name]._actions:
        if action.option_strings and action.help is None:
            pytest.fail(f"kinesync {name} {action.option_strings[0]} has no help")


def test_version_says_how_the_kernels_run(capsys):
    from kinesync.io.kernel import backend
    from kinesync.tools.kernels import warm

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    out = capsys.readouterr()
    lines = (out.out + out.err).splitlines()
    assert lines[0].startswith("kinesync ") and lines[1] == f"kernels: {backend(warm=warm())}"
    assert lines[1].startswith("kernels: numba ")
