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
    written: list[float] = []
    cams["a"].say("FINAL", status="final", revision=1)

    def messages() -> list:  # a message sent with the report comes a turn after it
        return [{"type": "FVL"}] if sent and clock.now > 0 else []

    def on_arrangement() -> bool:
        written.append(clock.now)
        return False

    follow(reports, messages, lambda: bool(written), lambda: False, on_arrangement, lambda: False,
           at_rest=lambda: at_rest)
    assert written and expected <= written[0] < expected + 0.15  # the loop looks every 0.05 s
