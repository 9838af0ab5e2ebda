"""The git commit of the code the engine runs, read once at engine start (the pure core cannot:
it runs no processes). Recorded in every run's snapshot (``software.git_commit``)."""

from __future__ import annotations

import subprocess
from pathlib import Path

__all__ = ["git_commit"]

PACKAGE_DIR = Path(__file__).resolve().parents[1]


def git_commit(where: Path = PACKAGE_DIR, timeout_s: float = 5.0) -> dict:
    """``{"git_commit": sha or None, "git_dirty": bool or None}`` of the checkout holding ``where``
    (None when it is not a git checkout, e.g. an installed wheel, or git is missing)."""
    def git(*args: str) -> str | None:
        try:
            out = subprocess.run(["git", "-C", str(where), *args], capture_output=True, text=True,
                                 timeout=timeout_s, check=False)
        except (OSError, subprocess.SubprocessError):
            return None
        return out.stdout if out.returncode == 0 else None

    sha = git("rev-parse", "HEAD")
    if not sha:
        return {"git_commit": None, "git_dirty": None}
    status = git("status", "--porcelain", "--untracked-files=no")
    return {"git_commit": sha.strip(), "git_dirty": None if status is None else bool(status.strip())}
