"""What every subcommand shares: the one-line user error (exit 2) and the argument parser that
reports bad arguments the same way."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["CliError", "QftlabArgumentParser", "read_token_file"]


class CliError(ValueError):
    """A user error on the command line: printed as one line, exit code 2."""


class QftlabArgumentParser(argparse.ArgumentParser):
    """argparse with a one-line error message and exit code 2."""

    def error(self, message: str):  # noqa: D401 - argparse API
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def read_token_file(path: str) -> str:
    """The token in ``--token-file``; CliError naming the option if it is unreadable or empty."""
    try:
        token = Path(path).read_text().strip()
    except OSError as exc:
        raise CliError(f"--token-file: cannot read {path}: {exc.strerror or exc}") from None
    if not token:
        raise CliError(f"--token-file: {path} is empty")
    return token
