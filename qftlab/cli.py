"""The single entry point `qftlab`: one subcommand per job.

Each subcommand lives in its own module under `qftlab.commands`, exposing
``add_parser(subparsers)`` (which must call ``set_defaults(func=run)``) and ``run(args) -> int``.
Bad input exits 2 with one line naming the argument, never a traceback.
"""

from __future__ import annotations

import argparse
import sys

from qftlab.commands import design, engine, rig_emulator, serve, simulate, study, study_runner
from qftlab.commands._common import CliError, QftlabArgumentParser
from rt_engine import __version__

__all__ = ["main", "CliError", "QftlabArgumentParser", "SUBCOMMANDS"]

# subcommand name -> module implementing add_parser/run
SUBCOMMANDS = {"simulate": simulate, "design": design, "engine": engine, "rig-emulator": rig_emulator,
               "serve": serve, "study": study, "study-runner": study_runner}


def build_parser() -> argparse.ArgumentParser:
    parser = QftlabArgumentParser(prog="qftlab", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"qftlab {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=QftlabArgumentParser)
    for mod in SUBCOMMANDS.values():
        mod.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except CliError as exc:
        sys.stderr.write(f"qftlab {args.command}: error: {exc}\n")
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
