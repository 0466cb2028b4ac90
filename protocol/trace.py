"""A run's trace as records: the section-5 envelopes of every message, as plain dicts (one JSON object
a line in ``trace.jsonl``), in their canonical order, counted, and printed as thesis table 5.7."""
from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable

def ordered(messages: list[dict]) -> list[dict]:
    """Messages in (round, sender, msg_id) order: the same file for the same run, whatever the timing."""
    return sorted(messages, key=lambda m: (m["round"], m["sender"], m["msg_id"]))


def counts(messages: list[dict]) -> tuple[Counter, dict[str, Counter]]:
    by_type, by_agent = Counter(), {}
    for message in messages:
        by_type[message["type"]] += 1
        by_agent.setdefault(message["sender"], Counter())[message["type"]] += 1
    return by_type, by_agent


def negotiation_messages(messages: list[dict]) -> list[dict]:
    """The messages less the PINGs and the ACKs answering them: those depend on how loaded the machine
    was, the rest of a trace is the same for the same scenario and seed."""
    pings = {(m["sender"], m["msg_id"]) for m in messages if m["type"] == "PING"}
    return [m for m in messages if m["type"] != "PING"
            and not (m["type"] == "ACK" and (m["receiver"], m["content"]["in_reply_to"]) in pings)]


def liveness_messages(messages: list[dict]) -> int:
    """PINGs and the ACKs answering them (see :func:`negotiation_messages`)."""
    return len(messages) - len(negotiation_messages(messages))


def between_routers(messages: list[dict], router_of: dict[str, str], hearers: Callable[[str], Iterable[str]]) -> int:
    """Deliveries that went from one router to another: per message, the routers other than its sender's
    that a receiver of it is attached to (a router forwards a sample once to each router with a
    subscriber to it). ``router_of``: agent -> its router; ``hearers(sender)``: who receives the
    sender's broadcasts. A launcher's recording of every message comes on top, and is not counted."""
    remote: dict[str, frozenset[str]] = {}
    crossed = 0
    for message in messages:
        sender, receiver = message["sender"], message["receiver"]
        home = router_of.get(sender)
        if home is None:
            continue
        if receiver != "*":
            crossed += receiver in router_of and router_of[receiver] != home
            continue
        if sender not in remote:
            remote[sender] = frozenset(router_of[r] for r in hearers(sender) if r in router_of) - {home}
        crossed += len(remote[sender])
    return crossed


def message_data(message: dict) -> str:
    """The data column of table 5.7: position, utility or value, NAK reason."""
    content = message["content"]
    parts = []
    if "position" in content:
        parts.append(",".join(f"{v:.4f}" for v in content["position"]))
    for key in ("utility", "adjusted_utility", "value"):
        if key in content:
            parts.append(f"{content[key]:.4f}")
    if "reason" in content and content["reason"]:
        parts.append(content["reason"])
    return " ".join(parts) or message["type"]


def table(messages: list[dict], revisions: list[dict] = ()) -> list[str]:
    """Thesis table 5.7: line, type, from, to, message data; a message repeating the sender's previous
    message of the same type and data is left out. ``revisions``: a living session's arrangements
    (result.json's), each marked where it came, after the events that led to it."""
    rows = [f"{'line':>5}  {'type':<5} {'from':<10} {'to':<10} message data"]
    pairs, after = marked(messages, revisions)
    last: dict[tuple[str, str], str] = {}
    line = 0
    for before, message in pairs:
        rows += before
        data = message_data(message)
        key = (message["sender"], message["type"])
        if last.get(key) == data and message["type"] not in ("RNR",):
            continue
        last[key] = data
        line += 1
        rows.append(f"{line:>5}  {message['type']:<5} {message['sender']:<10} {message['receiver']:<10} {data}")
    return rows + after


def marked(messages: list[dict], revisions: list[dict] = ()) -> tuple[list[tuple[list[str], dict]], list[str]]:
    """The messages in trace order, each with the lines of :func:`revision_marks` that come before it, and
    the lines that come after the last (the session's latest arrangement): as the trace table and the
    recording's timeline both show them."""
    marks = revision_marks(revisions)
    pairs = [(marks.pop(index, []), message) for index, message in enumerate(ordered(messages))]
    return pairs, [row for index in sorted(marks) for row in marks[index]]


def revision_marks(revisions: list[dict]) -> dict[int, list[str]]:
    """index in the ordered trace -> the lines saying what happened before that message: an arrangement
    after the messages that made it (``messages`` of result.json's revisions counts them), then the
    events that came next."""
    marks: dict[int, list[str]] = {}
    previous = 0
    for revision in revisions:
        if revision.get("events"):  # what happened since the arrangement before, which led to this one
            before = marks.setdefault(previous, [])
            before += [f"----- event: {event}" for event in revision["events"]]
        at = marks.setdefault(revision["messages"], [])
        state = "converged" if revision["converged"] else "NOT converged"
        checked = "ok" if revision["invariants"]["ok"] else "VIOLATED"
        at.append(f"----- arrangement {revision['revision']} (scene revision {revision['scene_revision']}): "
                  f"{state}, coverage {revision['coverage']:.4f}, invariants {checked}")
        previous = revision["messages"]
    return marks
