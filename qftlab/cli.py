"""The single entry point `qftlab`: one subcommand per job.

Each subcommand lives in its own module exposing ``add_parser(subparsers)`` (which must call
``set_defaults(func=run)``) and ``run(args) -> int``. Bad input exits 2 with one line naming
the argument, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

__all__ = ["main", "CliError", "QftlabArgumentParser"]

# subcommand name -> module implementing add_parser/run
SUBCOMMANDS = {
    "simulate": "rt_engine.cli_simulate",
    "design": "rt_engine.qft.cli",
    "engine": "rt_engine.engine_cli",
    "rig-emulator": "rt_engine.rigs.emulator_cli",
    "serve": "backend.serve",
}


class CliError(ValueError):
    """A user error on the command line: printed as one line, exit code 2."""


class QftlabArgumentParser(argparse.ArgumentParser):
    """argparse with a one-line error message and exit code 2."""

    def error(self, message: str):  # noqa: D401 - argparse API
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    parser = QftlabArgumentParser(prog="qftlab", description=__doc__.splitlines()[0])
    from qftlab import __version__

    parser.add_argument("--version", action="version", version=f"qftlab {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=QftlabArgumentParser)
    for modname in SUBCOMMANDS.values():
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as exc:  # a part not built yet must not break the others
            if exc.name and modname.startswith(exc.name):
                continue
            raise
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
