"""Scene events over the bus. ``vantage event`` (or a launcher, from a scenario's ``events:``) puts an
:class:`EventRequest` on ``vantage/<s>/control/event``; the scene server applies it as a new revision
(scene/revision.py) on a thread of its own, answering queries from the old one meanwhile, and puts a
:class:`RevisionNotice` on ``vantage/<s>/scene/revised`` (what changed, or why it was refused), which the
cameras follow (agents/camera_agent.py). Its attachment holds the changed rows the notice lists (an npz,
``<entry>_offsets`` and ``<entry>_facets`` or ``<entry>_packed`` in each table's layout): one put to every
camera instead of a query from each of them (64 cameras' queries took a second on two cores)."""
from __future__ import annotations

import logging
import queue
import threading
import time

import zenoh
from pydantic import ValidationError

from protocol import keys
from protocol.requests import Request, ask, new_request_id
from scene.errors import InputError
from scene.events import SCENE_EVENTS, Event, describe_event
from scene.npz import arrays_to_npz, npz_arrays

log = logging.getLogger(__name__)

NOTICE_WAIT_S = 2.0
"""How long a camera waits for the notice of a revision whose token it sees before it takes the revision
without it (its tables fetched whole): the notice is put first, and comes within milliseconds."""


class EventRequest(Request):
    event: Event


class RevisionNotice(Request):
    """A new scene revision, or (``problem`` set) an event refused: ``field`` and ``problem`` say why."""

    revision: int
    event: str = ""
    applied: Event | None = None
    """The event itself: whoever follows the session (its launcher) can make the same revision."""
    changed_entries: list[int] = []
    changed_candidates: dict[int, list[int]] = {}
    """Of ``changed_entries``, those whose candidates and target numbering are as before: the candidates
    whose rows changed (scene/revision.py). A camera holding such a table fetches those rows only."""
    regrouped_entries: list[int] = []
    """The camera entries whose neighbourhood (or the graph's diameter) changed: they ask for it again."""
    targets_changed: bool = False
    weights: dict[str, float] | None = None
    """Every target's weight, if this revision changed one (a weight event: no table changed); a camera
    values its actions anew with them."""
    recomputed_candidates: int = 0
    seconds: float = 0.0
    field: str | None = None
    problem: str | None = None
    missed: bool = False
    """Made by a camera itself (RevisionWatch.newer_than), for revisions whose notices it did not hear:
    everything may have changed, its neighbourhood too."""


class EventApplier:
    """The scene server's side: requests queued as they come, applied one at a time; ``service`` is the
    scene server's SceneService (its ``number`` and ``take``)."""

    def __init__(self, session: zenoh.Session, session_id: str, service, warm: bool = False):
        self.session, self.session_id, self.service = session, session_id, service
        self.warm = warm
        """Make a revision that changes nothing first (a living session's scene server): the first event's
        revision then costs what the next ones do (the geometry's compiled kernels loaded, 0.3-0.4 s)."""
        self.dropped = 0
        """Requests that were not an EventRequest: dropped, never a crash."""
        self._requests: queue.Queue[EventRequest | None] = queue.Queue()
        self._subscriber = session.declare_subscriber(keys.event(session_id), self._on_request)
        self._worker = threading.Thread(target=self._work, name="scene-events", daemon=True)
        self._worker.start()

    def _on_request(self, sample: zenoh.Sample) -> None:
        try:
            self._requests.put(EventRequest.model_validate_json(sample.payload.to_bytes()))
        except ValidationError as error:
            self.dropped += 1
            log.warning("dropped an unreadable event request (%d so far): %s", self.dropped,
                        error.errors()[0].get("msg", "invalid"))

    def _work(self) -> None:
        if self.warm:
            self._warm_up()
        token = None
        while (request := self._requests.get()) is not None:
            notice = self.apply(request)
            # blocked, not dropped, where a link is congested: a camera that missed its notice would plan on
            # the old tables (a notice of 250 KB of rows to 64 cameras lost one, or the asker's, in 2 of 3 tries)
            self.session.put(keys.revised(self.session_id), notice.model_dump_json(),
                             attachment=rows_attachment(self.service.problem, notice),
                             congestion_control=zenoh.CongestionControl.BLOCK)
            if notice.problem is None:  # the revision's token after its notice: a camera that hears both takes the notice
                old, token = token, self.session.liveliness().declare_token(keys.scene_revision(self.session_id, notice.revision))
                if old is not None:
                    old.undeclare()

    def _warm_up(self) -> None:
        from scene.revision import warm_up

        try:
            log.info("event path warm in %.2f s", warm_up(self.service.problem))
        except InputError as error:
            log.warning("the event path was not warmed: %s", error.line())

    def apply(self, request: EventRequest) -> RevisionNotice:
        from scene.revision import revise  # geometry: the scene server's, not a camera's (it imports this module)

        event = request.event
        number = self.service.number + 1
        if not isinstance(event, SCENE_EVENTS):
            return RevisionNotice(request=request.request, revision=number - 1, field="event",
                                  problem=f"{event.kind} is a camera event: the launcher's, not the scene server's")
        try:
            revision = revise(self.service.problem, event, number, field=event.kind)
            revision.problem.agents_tables()
        except InputError as error:
            log.warning("event refused: %s", error.line())
            return RevisionNotice(request=request.request, revision=number - 1, field=error.field,
                                  problem=error.problem)
        regrouped = self.service.take(revision)
        log.info("REVISION %d: %s; tables changed: entries %s%s (%d candidates computed again, %.2f s)",
                 number, describe_event(event), sorted(revision.changed),
                 ", and the target set" if revision.targets_changed else "", revision.recomputed, revision.seconds)
        return RevisionNotice(request=request.request, revision=number, event=revision.event, applied=event,
                              changed_entries=sorted(revision.changed), regrouped_entries=sorted(regrouped),
                              changed_candidates={e: ids.tolist() for e, ids in revision.changed_candidates.items()},
                              targets_changed=revision.targets_changed, weights=revision.weights,
                              recomputed_candidates=revision.recomputed, seconds=round(revision.seconds, 3))

    def close(self) -> None:
        self._requests.put(None)
        self._subscriber.undeclare()
        self._worker.join(timeout=5.0)


def rows_attachment(problem, notice: RevisionNotice) -> bytes | None:
    """The rows of the candidates a revision's notice lists as changed, in ``problem`` (the revised one):
    the notice's attachment."""
    if notice.problem is not None or not notice.changed_candidates:
        return None
    return arrays_to_npz(**{f"{entry}_{name}": values for entry, candidates in notice.changed_candidates.items()
                            for name, values in problem.inspected_rows(entry).served(candidates).items()})


def request_event(session: zenoh.Session, session_id: str, event, timeout_s: float) -> RevisionNotice | None:
    """Ask the session's scene server to apply ``event``; its notice, or None if none came in ``timeout_s``."""
    request_id = new_request_id()
    payload = EventRequest(request=request_id, event=event).model_dump_json().encode()
    return ask(session, keys.event(session_id), payload, request_id, keys.revised(session_id), RevisionNotice,
               timeout_s)


class RevisionWatch:
    """A camera's side: the revisions announced (set on Zenoh's thread, read on the agent's). Declared
    before the camera fetches its tables: a revision made meanwhile is heard, and fetched again."""

    def __init__(self, session: zenoh.Session, session_id: str):
        self._lock = threading.Lock()
        self._notices: dict[int, RevisionNotice] = {}
        self._rows: dict[int, bytes | dict] = {}
        """revision -> its notice's attachment (the changed rows it lists), as heard, then as read."""
        self.dropped = 0
        self.announced: tuple[int, float] = (0, 0.0)
        """The newest revision whose token is here, and when it was first seen (monotonic seconds)."""
        self._subscriber = session.declare_subscriber(keys.revised(session_id), self._on_notice)
        self._tokens = session.liveliness().declare_subscriber(keys.scene_revision(session_id), self._on_token,
                                                               history=True)

    def _on_token(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self.token_seen(str(sample.key_expr).rsplit("/", 1)[-1], time.monotonic())

    def token_seen(self, number: str, now: float) -> None:
        """A revision's token, as heard: its number (the key's last part)."""
        try:
            revision = int(number)
        except ValueError:
            self.dropped += 1
            return
        with self._lock:
            if revision > self.announced[0]:
                self.announced = (revision, now)

    def _on_notice(self, sample: zenoh.Sample) -> None:
        self.take(sample.payload.to_bytes(), None if sample.attachment is None else sample.attachment.to_bytes())

    def take(self, payload: bytes, rows: bytes | None) -> None:
        """A notice put on the revisions key, with its attachment (the changed rows), as heard."""
        try:
            notice = RevisionNotice.model_validate_json(payload)
        except ValidationError:
            self.dropped += 1
            return
        if notice.problem is None:
            with self._lock:
                self._notices[notice.revision] = notice
                if rows is not None:
                    self._rows[notice.revision] = rows

    def changed_rows(self, revision: int, entry: int):
        """The rows of ``entry`` that revision ``revision`` changed (of the candidates its notice lists, in
        their order), in the client's layout (scene/client.py ``inspected``); None if its notice came
        without them or they cannot be read (the table is then fetched whole)."""
        arrays = self._decoded(revision)
        if f"{entry}_packed" in arrays:
            packed = arrays[f"{entry}_packed"]
            return packed.reshape(-1, packed.shape[-1])
        if f"{entry}_offsets" in arrays and f"{entry}_facets" in arrays:
            return arrays[f"{entry}_offsets"], arrays[f"{entry}_facets"]
        return None

    def _decoded(self, revision: int) -> dict:
        """A notice's attachment, read once (every camera of a plant holds several changed tables)."""
        with self._lock:
            payload = self._rows.get(revision)
        if not isinstance(payload, bytes):
            return payload or {}
        try:
            arrays = npz_arrays(payload)
        except (ValueError, OSError, EOFError) as error:
            log.warning("the rows of scene revision %d are unreadable (%s): tables fetched whole", revision, error)
            arrays = {}
        with self._lock:
            self._rows[revision] = arrays
        return arrays

    def newest(self) -> int:
        """The number of the newest revision heard (0: none)."""
        with self._lock:
            return max(self._notices, default=0)

    def after(self, revision: int) -> list[RevisionNotice]:
        """The revisions past ``revision`` heard, in order."""
        with self._lock:
            return [n for r, n in sorted(self._notices.items()) if r > revision]

    def newer_than(self, revision: int) -> RevisionNotice | None:
        """Every revision past ``revision`` heard, as one: the newest number, every entry any changed, the
        target set if any changed it (a camera busy with one revision while the next came takes both). A
        revision between them not heard: everything changed, as far as the camera can tell."""
        newer = self.after(revision)
        number, since = self.announced
        if number > max([revision] + [n.revision for n in newer]) and time.monotonic() - since >= NOTICE_WAIT_S:
            # a revision whose notice never came (my link was down): everything, as far as I can tell, changed
            return RevisionNotice(revision=number, event=f"scene revision {number} (its notice was not heard)",
                                  targets_changed=True, missed=True)
        if not newer:
            return None
        missed = [n.revision for n in newer] != list(range(revision + 1, newer[-1].revision + 1))
        return RevisionNotice(revision=newer[-1].revision, event="; ".join(n.event for n in newer),
                              changed_entries=sorted({e for n in newer for e in n.changed_entries}),
                              regrouped_entries=sorted({e for n in newer for e in n.regrouped_entries}),
                              targets_changed=missed or any(n.targets_changed for n in newer), missed=missed,
                              weights=next((n.weights for n in reversed(newer) if n.weights is not None), None))

    def close(self) -> None:
        self._subscriber.undeclare()
        self._tokens.undeclare()
