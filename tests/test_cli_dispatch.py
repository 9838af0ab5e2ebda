"""The single entry point: every subcommand registers, bad input exits 2 with one line."""

from __future__ import annotations

import subprocess
import sys

import pytest

from qftlab.cli import SUBCOMMANDS, build_parser, main


def test_every_subcommand_is_registered():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert set(sub.choices) == set(SUBCOMMANDS)


def test_unknown_subcommand_exits_2_with_one_line(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["no-such-command"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no-such-command" in err[0]


def test_console_script_runs_as_a_process():
    out = subprocess.run([sys.executable, "-m", "qftlab", "--version"], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0 and out.stdout.startswith("qftlab ")
