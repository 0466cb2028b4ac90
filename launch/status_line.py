"""Status on stderr during long work: one line rewritten in place on a terminal."""
from __future__ import annotations

import sys
import time


class StatusLine:
    """One line rewritten in place on a terminal, at most every ``every_s``; elsewhere only the final one
    (or nothing, with ``final_elsewhere`` False)."""

    def __init__(self, stream=None, every_s: float = 0.25, final_elsewhere: bool = True):
        # sys.stderr as it is now, not as it was at import (a test's captured stream, closed since)
        self.stream, self.every_s, self._last = stream or sys.stderr, every_s, 0.0
        self.final_elsewhere = final_elsewhere

    def due(self, final: bool) -> bool:
        now = time.monotonic()
        if not final and now - self._last < self.every_s:
            return False
        self._last = now
        return True

    def show(self, text: str, final: bool) -> None:
        if self.stream.isatty():
            self.stream.write("\r" + text + ("\n" if final else ""))
        elif final and self.final_elsewhere:
            self.stream.write(text + "\n")
        else:
            return
        self.stream.flush()


class ProgressLine(StatusLine):
    """``done/total`` of a long step (a feature table, a sweep), with the time taken; shown on a terminal
    only: a pipe or a log gets the command's own output, not its progress."""

    def __init__(self, label: str, stream=None):
        super().__init__(stream, every_s=0.2, final_elsewhere=False)
        self.label, self.started = label, time.monotonic()

    def __call__(self, done: int, total: int) -> None:
        if self.due(done >= total):
            self.show(f"{self.label}: {done}/{total} ({100.0 * done / max(total, 1):.0f}%) "
                      f"{time.monotonic() - self.started:.1f}s", done >= total)
