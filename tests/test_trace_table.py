"""``vantage trace``'s table of a living session (protocol/trace.py): each arrangement marked after the
messages that made it, the events that followed it before the messages they caused."""
from __future__ import annotations

from protocol.trace import table


def _message(msg_id: int, round_: int, sender: str = "cam-1") -> dict:
    return {"msg_id": msg_id, "sender": sender, "receiver": "*", "type": "FVL", "session": "s", "round": round_,
            "content": {"position": [float(msg_id), 0.0, 0.0], "target": "Target1", "visible": []}}


def _revision(number: int, scene: int, messages: int, events: list[str]) -> dict:
    return {"revision": number, "scene_revision": scene, "events": events, "converged": True,
            "invariants": {"ok": True, "violations": []}, "coverage": 0.5, "messages": messages}


def test_arrangements_and_events_are_marked_between_the_messages():
    messages = [_message(k, k) for k in range(5)]
    revisions = [_revision(1, 0, 3, []), _revision(2, 1, 5, ["move Fixture1 by [0.1, 0.0, 0.0] m"]),
                 _revision(3, 1, 5, ["stop camera cam-2"])]
    rows = table(messages, revisions)[1:]
    assert [row.split()[1] if not row.startswith("-----") else row for row in rows] == [
        "FVL", "FVL", "FVL",
        "----- arrangement 1 (scene revision 0): converged, coverage 0.5000, invariants ok",
        "----- event: move Fixture1 by [0.1, 0.0, 0.0] m",
        "FVL", "FVL",
        "----- arrangement 2 (scene revision 1): converged, coverage 0.5000, invariants ok",
        "----- event: stop camera cam-2",
        "----- arrangement 3 (scene revision 1): converged, coverage 0.5000, invariants ok"]
    assert table(messages) == [row for row in table(messages, revisions) if not row.startswith("-----")]
