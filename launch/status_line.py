"""Status on stderr during long work: one line rewritten in place on a terminal."""
from __future__ import annotations

import shutil
import sys
import threading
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


class ProgressLine:
    """``done/total`` of a long step (feature tables, a sweep, a large run's start) with the time taken
    and the time left (tqdm), on a terminal only: a pipe or a log gets the command's own output, not its
    progress. ``done`` may be fractional (a step of several parts, each reporting its own progress)."""

    def __init__(self, label: str, stream=None):
        # sys.stderr as it is now, not as it was at import (a test's captured stream, closed since)
        self.label, self.stream = label, stream or sys.stderr
        self._bar = None

    def __call__(self, done: float, total: float) -> None:
        from tqdm import tqdm  # on the first report only: a process that reports nothing never imports it

        if self._bar is None:
            # the size shutil gives (80 x 24 where a bare pty says 0 x 0, and tqdm then drew nothing)
            columns, lines = shutil.get_terminal_size()
            self._bar = tqdm(total=total, desc=self.label, file=self.stream, disable=not self._tty(), mininterval=0.2,
                             ncols=columns, nrows=lines, bar_format=BAR)
        self._bar.total = total
        self._bar.update(done - self._bar.n)
        if done >= total:
            self._bar.close()

    def _tty(self) -> bool:
        try:
            return self.stream.isatty()
        except (AttributeError, ValueError):
            return False


BAR = "{desc}: {percentage:3.0f}%|{bar}| {n:.4g}/{total:.4g} [{elapsed}<{remaining}]"
"""tqdm's line with the counts as numbers, not rates: a part done is a fraction of a camera entry."""


class Countdown:
    """A step bounded by a time limit, not by a count (a solver's): its progress is the time spent out of
    the limit, shown by a thread every ``every_s`` while the ``with`` block runs; the time left is at most
    what it shows."""

    def __init__(self, label: str, limit_s: float, stream=None, every_s: float = 0.5):
        self.progress, self.limit_s, self.every_s = ProgressLine(label, stream), max(limit_s, 1e-3), every_s
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._tick, name="countdown", daemon=True)

    def _tick(self) -> None:
        started = time.monotonic()
        while not self._done.wait(self.every_s):
            self.progress(min(time.monotonic() - started, self.limit_s * 0.999), self.limit_s)

    def __enter__(self) -> "Countdown":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._done.set()
        self._thread.join()
        self.progress(self.limit_s, self.limit_s)
