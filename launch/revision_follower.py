"""The launcher of a living session follows the scene server's revisions: it makes each announced one
itself (its events, applied in order, give the same scene and tables; the rows its notice brings are taken,
not computed again), to check the arrangement planned for it. Made on a thread of its own: made on the session's loop, its second of geometry kept the loop
from reading the cameras' reports, and the window of rest began that much later."""
from __future__ import annotations

import logging
import threading

log = logging.getLogger(__name__)


def followed(problem, revisions) -> tuple:
    """``problem`` in the scene server's latest revision, and the revisions' notices made."""
    from scene.revision import revise

    made = revisions.after(problem.revision)
    for notice in made:
        problem = revise(problem, notice.applied, notice.revision, known=known_rows(notice, revisions)).problem
    return problem, made


def known_rows(notice, revisions):
    """The rows a notice (and its attachment, which ``revisions`` holds) gives of its revision; None for a
    revision of the target set (every row renumbered: made here whole)."""
    import numpy as np

    from scene.inspected_rows import InspectedRows
    from scene.revision import KnownRows

    if notice.targets_changed or notice.missed:
        return None
    rows = {}
    for entry, candidates in notice.changed_candidates.items():
        layout = revisions.changed_rows(notice.revision, entry)
        if layout is not None:
            rows[entry] = (np.asarray(candidates, dtype=np.int64), *InspectedRows.ragged(layout))
    return KnownRows(frozenset(notice.changed_entries), rows)


class RevisionFollower:
    """``problem`` kept in the latest revision ``revisions`` (scene/event_feed.py RevisionWatch) announces."""

    def __init__(self, problem, revisions):
        self.problem, self.revisions = problem, revisions
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self._made: list = []
        self.failed: str | None = None
        """Why a revision could not be made here (the launcher then checks in the last one it made)."""

    def warm(self) -> None:
        """Make, on the thread, a revision that changes nothing (scene/revision.py ``warm_up``): the first
        event's then costs the launcher what the next ones do, and its arrangement is written that much
        sooner (its 0.4 s of kernels loaded came after the cameras had settled)."""
        from scene.revision import warm_up

        def warm() -> None:
            try:
                log.info("the launcher's event path warm in %.2f s", warm_up(self.problem))
            except Exception as error:  # a slower first revision, not a failed session
                log.warning("the launcher's event path was not warmed: %s", error)

        self._thread = threading.Thread(target=warm, name="revisions-warm", daemon=True)
        self._thread.start()

    def poll(self) -> list:
        """Begin making the revisions announced since, on the thread, unless it is busy; the notices of
        those made since the last call."""
        if self.failed is None and (self._thread is None or not self._thread.is_alive()):
            if self.revisions.after(self.problem.revision):
                self._thread = threading.Thread(target=self._follow, name="revisions", daemon=True)
                self._thread.start()
        with self._lock:
            made, self._made = self._made, []
        return made

    def latest(self) -> list:
        """Every revision announced made (waiting for the one being made); the notices made since the last
        call."""
        if self._thread is not None:
            self._thread.join()
        self._follow()
        return self.poll()

    def _follow(self) -> None:
        if self.failed is not None:
            return
        try:
            problem, made = followed(self.problem, self.revisions)
        except Exception as error:  # the scene server made it: a failure here is the launcher's alone
            self.failed = f"{type(error).__name__}: {error}"
            log.error("the launcher could not make scene revision %d: %s", self.problem.revision + 1, self.failed)
            return
        with self._lock:
            self.problem = problem
            self._made.extend(made)
