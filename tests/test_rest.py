"""When a living session's launcher writes a new arrangement (launch/living.py): at once when every camera
says it took the new scene revision and stays and nothing was sent, else after the window of rest. On a
fake clock: no sleeps."""
from __future__ import annotations

import json
import queue

import pytest

import launch.living as living
from launch.living import QUIET_S, SETTLE_S, LatestReports, follow


class _Popen:
    def poll(self):
        return None


class _Process:
    def __init__(self):
        self.lines: queue.Queue = queue.Queue()
        self.popen = _Popen()

    def say(self, kind: str, **fields) -> None:
        self.lines.put(f"{kind} {json.dumps(fields)}")


class _Clock:
    def __init__(self):
        self.now = 0.0

    def monotonic(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += seconds


def _first_arrangement(reports: LatestReports, messages, **options) -> float:
    """When ``follow`` first writes an arrangement, on the fake clock."""
    written: list[float] = []

    def on_arrangement() -> bool:
        written.append(living.time.monotonic())
        return False

    follow(reports, messages, lambda: bool(written), lambda: False, on_arrangement, lambda: False, **options)
    return written[0]


def test_every_camera_must_have_taken_the_revision_and_none_deferred():
    cams = {"a": _Process(), "b": _Process()}
    reports = LatestReports(cams)
    for process in cams.values():
        process.say("FINAL", status="final", revision=0)
    reports.poll()
    assert reports.took(0) and not reports.took(1)
    cams["a"].say("FINAL", status="final", revision=1)
    reports.poll()
    assert not reports.took(1)  # b has not said
    cams["b"].say("TOOK", id="b", revision=1)  # nothing b holds changed
    reports.poll()
    assert reports.took(1)
    cams["b"].say("BUSY", id="b", until_s=0.4)  # a re-entry deferred: not at rest
    reports.poll()
    assert not reports.took(1)
    cams["b"].say("FINAL", status="final", revision=1)
    reports.poll()
    assert reports.took(1)


@pytest.mark.parametrize("sent, at_rest, expected", [
    (False, True, QUIET_S), (True, True, SETTLE_S), (False, False, SETTLE_S)],
    ids=["quiet and at rest", "a message came", "not all took it"])
def test_the_window_of_rest(monkeypatch, sent, at_rest, expected):
    clock = _Clock()
    monkeypatch.setattr(living, "time", clock)
    cams = {"a": _Process()}
    reports = LatestReports(cams)
    cams["a"].say("FINAL", status="final", revision=1)

    def messages() -> list:  # a message sent with the report comes a turn after it
        return [{"type": "FVL"}] if sent and clock.now > 0 else []

    written = _first_arrangement(reports, messages, at_rest=lambda: at_rest)
    assert expected <= written < expected + 0.15  # the loop looks every 0.05 s


def _two_cameras(monkeypatch, b_revision: int):
    """On the fake clock, cameras a (final in revision 1) and b (final in ``b_revision``)."""
    clock = _Clock()
    monkeypatch.setattr(living, "time", clock)
    cams = {"a": _Process(), "b": _Process()}
    cams["a"].say("FINAL", status="final", revision=1)
    cams["b"].say("FINAL", status="final", revision=b_revision)
    return clock, cams, LatestReports(cams)


def test_a_deferred_reentry_holds_the_arrangement_until_the_camera_reports(monkeypatch):
    """A camera that said BUSY (a re-entry deferred past the window) will move: no arrangement is written
    before it reports, however long the session has been quiet."""
    clock, cams, reports = _two_cameras(monkeypatch, b_revision=1)
    cams["b"].say("BUSY", id="b", until_s=3.0)

    def messages() -> list:
        if clock.now >= 3.0 and not reports.latest["b"].get("moved"):
            cams["b"].say("FINAL", status="final", revision=1, moved=True)
        return []

    assert _first_arrangement(reports, messages, pending=True) >= 3.0 and reports.latest["b"]["moved"]


def test_a_camera_that_ended_while_deferring_holds_nothing():
    cams = {"a": _Process(), "b": _Process()}
    reports = LatestReports(cams)
    cams["b"].say("BUSY", id="b", until_s=3.0)
    reports.poll()
    assert reports.deferred()
    cams["b"].popen = type("Ended", (), {"poll": lambda self: 1})()
    assert not reports.deferred()


def test_a_new_revision_is_written_only_once_every_camera_has_taken_it(monkeypatch):
    """The launcher made revision 1 and the session has long been quiet: that is no rest until each camera
    says it took it (here b, 2 s later: its notice was slow)."""
    clock, cams, reports = _two_cameras(monkeypatch, b_revision=0)

    def messages() -> list:
        if clock.now >= 2.0 and reports.taken.get("b") == 0:
            cams["b"].say("TOOK", id="b", revision=1)
        return []

    written = _first_arrangement(reports, messages, pending=True, untaken=lambda: not reports.took(1),
                                 at_rest=lambda: reports.took(1))
    assert 2.0 <= written < 2.0 + QUIET_S + 0.15
