"""Hostile input on the bus: a flood of random, malformed, oversize, foreign-session, unknown-sender and
impersonating messages during a run changes nothing but the dropped-message counters."""
from __future__ import annotations

import json
import threading

import numpy as np
import zenoh

from launch.run import run
from conftest import ROOT
from protocol import keys
from protocol.codec import encode, to_wire
from protocol.messages import FVL, Envelope
from protocol.transport import client_config

SCENARIO = str(ROOT / "scenarios" / "multi_target_3cams.yaml")


def hostile_payloads(session_id: str, rng: np.random.Generator):
    """(the sender part of the key to publish on, payload)."""
    fvl = FVL(position=(0.1, 0.2, 1.0), target="Target1", visible=[1, 2, 3], inspected=[4, 5], utility=99.0)
    for k in range(3000):
        yield "flooder", bytes(rng.integers(0, 256, size=int(rng.integers(1, 400)), dtype=np.uint8))
    for k in range(3000):
        wire = to_wire(Envelope(msg_id=k, sender="cam-1", receiver="*", session=session_id, round=0, content=fvl))
        wire[["msg_id", "type", "content", "round", "receiver"][k % 5]] = ["x", None, 7, -1, {"a": 1}][k % 5]
        yield "cam-1", json.dumps(wire).encode()
    for k in range(5):
        yield "flooder", b"{" + b" " * (1 << 20) + b"}"
    for k in range(2000):
        yield "cam-2", encode(Envelope(msg_id=k, sender="cam-2", receiver="*", session="someone-else", round=0,
                                       content=fvl))
    for k in range(2000):
        yield "intruder", encode(Envelope(msg_id=k, sender="intruder", receiver="*", session=session_id,
                                          round=k % 5, content=fvl))
    for k in range(2000):  # well-formed, of this session, claiming to be cam-1 on another sender's key
        yield "flooder", encode(Envelope(msg_id=k, sender="cam-1", receiver="*", session=session_id, round=k % 5,
                                         content=fvl))


def flood(endpoint: str, started: threading.Event, stop: threading.Event, ready: threading.Event,
          counts: list[int]) -> None:
    rng = np.random.default_rng(17)
    with zenoh.open(client_config(endpoint)) as session:
        found = []
        arrived = threading.Event()

        def on_token(sample):
            if sample.kind == zenoh.SampleKind.PUT:  # a new run's server, not the end of an old one
                found.append(keys.session_of(str(sample.key_expr)))
                arrived.set()

        session.liveliness().declare_subscriber("vantage/*/alive/*", on_token)
        ready.set()
        if not arrived.wait(120):
            return
        session_id = found[0]
        started.set()
        sent = 0
        while not stop.is_set():  # until the run is over: the negotiation itself takes about a second
            for sender, payload in hostile_payloads(session_id, rng):
                if stop.is_set():
                    break
                target = "all" if sent % 2 else "cam-1"
                session.put(f"vantage/{session_id}/msg/{target}/{sender}", payload)
                sent += 1
        counts.append(sent)


def placement(out):
    result = json.loads((out / "result.json").read_text())
    return result, [(a["id"], a["position"], a["target"]) for a in result["agents"]]


def test_flood_changes_nothing_but_the_counters(router, tmp_path):
    assert run(SCENARIO, out=str(tmp_path / "clean"), connect=router) == 0
    _, clean = placement(tmp_path / "clean")
    started, stop = threading.Event(), threading.Event()
    ready = threading.Event()
    counts: list[int] = []
    flooder = threading.Thread(target=flood, args=(router, started, stop, ready, counts), daemon=True)
    flooder.start()
    assert ready.wait(30)  # subscribed before the run starts its scene server
    try:
        # cam-3 starts 5 s late: the live agents wait for it under the flood, however busy the machine (at 3 s
        # a loaded machine's flooder had sent 9,927 of its 10,000 by the end of the run)
        assert run(SCENARIO, out=str(tmp_path / "flooded"), connect=router, start_delays={"cam-3": 5.0}) == 0
    finally:
        stop.set()
        flooder.join(30)
    assert started.is_set() and counts and counts[0] >= 10_000
    result, flooded = placement(tmp_path / "flooded")
    assert flooded == clean
    dropped = result["messages"]["dropped"]
    assert sum(dropped.values()) >= 10_000
    assert dropped["malformed"] > 0 and dropped["foreign_session"] > 0 and dropped["oversize"] > 0
    assert dropped["unknown_sender"] > 0 and dropped["impersonation"] > 0


def test_two_sessions_on_one_router_stay_apart(router, tmp_path):
    """Two runs at once through one router, with the same camera ids: each ends where it ends alone, and
    no agent ever receives a message of the other session."""
    scenarios = {"a": str(ROOT / "scenarios" / "multi_target_2cams.yaml"), "b": str(ROOT / "scenarios" / "dxf_cell.yaml")}
    alone = {}
    for name, scenario in scenarios.items():
        assert run(scenario, out=str(tmp_path / f"{name}-alone"), connect=router) == 0
        alone[name] = placement(tmp_path / f"{name}-alone")[1]
    codes = {}
    threads = [threading.Thread(target=lambda n=name, s=scenario: codes.__setitem__(
        n, run(s, out=str(tmp_path / f"{n}-together"), connect=router))) for name, scenario in scenarios.items()]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(300)
    assert codes == {"a": 0, "b": 0}
    for name in scenarios:
        result, together = placement(tmp_path / f"{name}-together")
        assert together == alone[name]
        assert all(agent["messages_dropped"]["foreign_session"] == 0 for agent in result["agents"])
        # the trace is the run's own traffic, all of it: as many messages as its agents count in their
        # FINAL reports (their own count, not the trace's), from them
        out = tmp_path / f"{name}-together"
        trace = [json.loads(line) for line in (out / "trace.jsonl").read_text().splitlines()]
        finals = [json.loads(line[len("FINAL "):]) for log in (out / "logs").glob("cam-*.log")
                  for line in log.read_text().splitlines() if line.startswith("FINAL ")]
        assert len(finals) == len(result["agents"]) and len(trace) == sum(final["sent"] for final in finals)
        assert {message["sender"] for message in trace} == {agent["id"] for agent in result["agents"]}
