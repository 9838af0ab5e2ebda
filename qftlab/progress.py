"""A progress bar for long CLI work: tqdm on stderr when it is a terminal, silent otherwise."""

from __future__ import annotations

import sys

__all__ = ["Progress"]


class Progress:
    """Callable progress reporter: ``p(done, total)`` or ``p(fraction)``.

    Shows a tqdm bar on stderr only when ``enabled`` and stderr is a TTY; otherwise every call
    is a no-op. Use as a context manager so the bar is closed.
    """

    def __init__(self, desc: str = "", enabled: bool = True, stream=None, unit: str = "%",
                 mininterval: float = 0.1):
        self.stream = stream if stream is not None else sys.stderr
        self.active = bool(enabled) and bool(getattr(self.stream, "isatty", lambda: False)())
        self._bar = None
        if self.active:
            from tqdm import tqdm

            self._bar = tqdm(total=100, desc=desc, unit=unit, file=self.stream, leave=False,
                             mininterval=mininterval,
                             bar_format="{desc} {percentage:3.0f}%|{bar}| {elapsed}<{remaining}")

    def __call__(self, done: float, total: float | None = None) -> None:
        if self._bar is None:
            return
        frac = done / total if total else done
        pct = max(0.0, min(100.0, 100.0 * float(frac)))
        self._bar.update(pct - self._bar.n)

    def set_description(self, desc: str) -> None:
        """Change the bar's label (e.g. the run being simulated)."""
        if self._bar is not None:
            self._bar.set_description_str(desc)

    def close(self) -> None:
        """Remove the bar."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
