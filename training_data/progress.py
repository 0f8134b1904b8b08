"""A plain-text progress bar with ETA on stderr (no dependency).

On a terminal the bar redraws in place; otherwise (a log file, CI) it prints one line per
finished run, so a background grid's log shows its progress too.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

__all__ = ["Progress", "format_duration"]


def format_duration(seconds: float) -> str:
    """``H:MM:SS`` of a duration in seconds (``--:--:--`` if unknown)."""
    if seconds != seconds or seconds < 0 or seconds == float("inf"):
        return "--:--:--"
    seconds = int(round(seconds))
    return f"{seconds // 3600:d}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


class Progress:
    """Progress of a grid: runs done out of the total, failures, elapsed time and ETA.

    Parameters
    ----------
    total : int
        Runs in the design.
    skipped : int
        Runs already stored before this invocation (counted as finished, not in the rate).
    label : str
        Shown at the start of each line.
    stream : text stream, optional
        Default ``sys.stderr``.
    enabled : bool
        If False, print nothing.
    """

    width = 24

    def __init__(
        self,
        total: int,
        skipped: int = 0,
        label: str = "grid",
        stream: TextIO | None = None,
        enabled: bool = True,
    ) -> None:
        self.total = total
        self.skipped = skipped
        self.done = 0
        self.failed = 0
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.start = time.monotonic()
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._render()

    @property
    def finished(self) -> int:
        """Runs done, including those stored before this invocation."""
        return self.skipped + self.done + self.failed

    def eta_seconds(self) -> float:
        """Seconds left at this invocation's rate (NaN before the first run ends)."""
        new = self.done + self.failed
        if new == 0:
            return float("nan")
        elapsed = time.monotonic() - self.start
        return elapsed / new * (self.total - self.finished)

    def update(self, status: str) -> None:
        """Count one finished run with status ``"done"`` or ``"failed"`` and redraw."""
        if status == "done":
            self.done += 1
        else:
            self.failed += 1
        self._render()

    def line(self) -> str:
        """The current progress line."""
        fraction = self.finished / self.total if self.total else 1.0
        filled = int(round(fraction * self.width))
        bar = "#" * filled + "-" * (self.width - filled)
        elapsed = time.monotonic() - self.start
        return (
            f"{self.label}: {self.finished}/{self.total} [{bar}] {100 * fraction:5.1f}% "
            f"| now {self.done} done, {self.failed} failed | elapsed {format_duration(elapsed)} "
            f"| ETA {format_duration(self.eta_seconds())}"
        )

    def _render(self) -> None:
        if not self.enabled:
            return
        if self._tty:
            self.stream.write("\r" + self.line())
        else:
            self.stream.write(self.line() + "\n")
        self.stream.flush()

    def close(self) -> None:
        """End the bar's line on a terminal."""
        if self.enabled and self._tty:
            self.stream.write("\n")
            self.stream.flush()
