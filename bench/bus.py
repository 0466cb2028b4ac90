"""Bus benchmark: FVL round trips and throughput between two processes through the router, and the
scene server's batched feature throughput, each beside an in-process baseline from the same run; then
the same round trips and a whole negotiation in a secure session (mTLS and the access list of
``vantage certs``) against a plain one, as ratios measured in the same run (goal: secure within 1.2x).

    .venv/bin/python bench/bus.py [--messages 2000] [--runs 5]
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import zenoh  # noqa: E402

from launch.process import ChildProcess, start_bus, vantage_command  # noqa: E402
from launch.run import run  # noqa: E402
from launch.secure import config_path, write_session_dir  # noqa: E402
from protocol import keys  # noqa: E402
from protocol.codec import Decoder, encode  # noqa: E402
from protocol.messages import FVL, Envelope  # noqa: E402
from protocol.exits import EXIT_TERMINATED  # noqa: E402
from protocol.transport import client_config, exit_on_sigterm  # noqa: E402
from scene.client import SceneClient  # noqa: E402
from scene.feature_table import FeatureTable  # noqa: E402
from scene.problem import build_problem  # noqa: E402
from scene.scenario import load_scenario  # noqa: E402

PING_KEY, PONG_KEY = keys.message("bench", "cam-2", "cam-1"), keys.message("bench", "cam-1", "cam-2")
"""cam-1 to cam-2 and back, on the keys a secure session's access list lets each of them use."""


def fvl(msg_id: int) -> bytes:
    content = FVL(position=(1.0, 2.0, 3.0), target="Target1", visible=list(range(0, 1200, 3)),
                  inspected=list(range(0, 2400, 4)), utility=31.9)
    return encode(Envelope(msg_id=msg_id, sender="cam-1", receiver="*", session="bench", round=0, content=content))


def echo(endpoint: str, config_file: str | None) -> None:
    """The second process (cam-2): decode every message and send it back."""
    exit_on_sigterm()
    with zenoh.open(client_config(endpoint, config_file=config_file)) as session:
        decoder = Decoder("bench")
        def bounce(sample):
            decoder.decode(sample.payload.to_bytes())
            session.put(PONG_KEY, sample.payload.to_bytes(), congestion_control=zenoh.CongestionControl.BLOCK)
        session.declare_subscriber(PING_KEY, bounce)
        print("READY echo", flush=True)
        while True:
            time.sleep(3600)


def percentiles(seconds: list[float]) -> tuple[float, float]:
    values = np.array(seconds) * 1e6
    return float(np.percentile(values, 50)), float(np.percentile(values, 99))


def bench_messages(endpoint: str, count: int, config_file: str | None = None) -> dict:
    payloads = [fvl(k) for k in range(count)]
    decoder = Decoder("bench")
    started = time.perf_counter()
    local = []
    for payload in payloads:
        t = time.perf_counter()
        decoder.decode(payload)
        local.append(time.perf_counter() - t)
    local_rate = count / (time.perf_counter() - started)
    with zenoh.open(client_config(endpoint, config_file=config_file)) as session:
        arrived = threading.Event()
        received = []
        def on_pong(sample):
            received.append(time.perf_counter())
            arrived.set()
        session.declare_subscriber(PONG_KEY, on_pong)
        time.sleep(0.5)  # subscriptions propagate through the router before the first put
        rtts = []
        for payload in payloads[: count // 2]:
            arrived.clear()
            t = time.perf_counter()
            session.put(PING_KEY, payload)
            arrived.wait(5)
            rtts.append(time.perf_counter() - t)
        received.clear()
        t = time.perf_counter()
        for payload in payloads:
            session.put(PING_KEY, payload, congestion_control=zenoh.CongestionControl.BLOCK)
        deadline = time.monotonic() + 30
        while len(received) < count and time.monotonic() < deadline:
            time.sleep(0.001)
        rate = len(received) / (time.perf_counter() - t)
    p50, p99 = percentiles(rtts)
    l50, l99 = percentiles(local)
    return {"bytes": len(payloads[0]), "p50": p50, "p99": p99, "rate": rate, "local_p50": l50, "local_p99": l99,
            "local_rate": local_rate}


def print_messages(plain: dict, secure: dict) -> None:
    print(f"FVL message: {plain['bytes']} bytes")
    print(f"round trip through the router: p50 {plain['p50']:.0f} us, p99 {plain['p99']:.0f} us   "
          f"(in-process decode: p50 {plain['local_p50']:.0f} us, p99 {plain['local_p99']:.0f} us)")
    print(f"throughput through the router and back: {plain['rate']:,.0f} msg/s   (in-process decode: "
          f"{plain['local_rate']:,.0f} msg/s, ratio {plain['rate'] / plain['local_rate']:.2f})")
    print(f"secure (mTLS + access list) round trip: p50 {secure['p50']:.0f} us, p99 {secure['p99']:.0f} us   "
          f"(ratio to plain: p50 {secure['p50'] / plain['p50']:.2f}, p99 {secure['p99'] / plain['p99']:.2f}); "
          f"throughput {secure['rate']:,.0f} msg/s (ratio {secure['rate'] / plain['rate']:.2f})")


def bench_scene(endpoint: str, scenario: Path) -> None:
    problem = build_problem(load_scenario(scenario))
    table = problem.features(0)
    batches = [np.arange(start, min(start + 512, table.n_candidates)) for start in range(0, table.n_candidates, 512)]
    started = time.perf_counter()
    for ids in batches:
        FeatureTable.from_bytes(table.subset(ids).to_bytes())
    local = table.n_candidates * table.n_targets / (time.perf_counter() - started)
    server = ChildProcess(vantage_command("scene-server", str(scenario), "--connect", endpoint, "--session", "bench"),
                          "scene-server")
    try:
        server.wait_ready(300)
        with zenoh.open(client_config(endpoint)) as session:
            client = SceneClient(session, "bench")
            started = time.perf_counter()
            client.features(0, table.n_candidates)
            remote = table.n_candidates * table.n_targets / (time.perf_counter() - started)
    finally:
        server.stop()
    print(f"scene server, batches of 512 candidates ({scenario.name}): {remote:,.0f} actions/s   "
          f"(in-process subset+serialise: {local:,.0f} actions/s, ratio {remote / local:.2f})")


def round_trips(count: int, secure: Path | None) -> dict:
    """Round trips cam-1 -> cam-2 -> cam-1 through a router of its own (a secure one with ``secure``); the
    router is stopped again."""
    transport = ["--secure", str(secure)] if secure else []
    bus, endpoint = start_bus(*transport, scheme="tls" if secure else "tcp")
    partner = None
    try:
        partner = ChildProcess([sys.executable, __file__, "--echo", endpoint, *transport], "echo")
        partner.wait_ready(30)
        return bench_messages(endpoint, count, config_path(secure, "cam-1") if secure else None)
    finally:
        if partner is not None:
            partner.stop()
        bus.stop()


def negotiation_s(scenario: Path, out: Path, secure: Path | None) -> float:
    """A whole ``vantage run`` of the scenario: its negotiation time (all agents ready to the end)."""
    assert run(str(scenario), out=str(out), secure=str(secure) if secure else None) == 0
    return json.loads((out / "result.json").read_text())["negotiation_time_s"]


def bench_negotiation(scenario: Path, folder: Path, secure: Path, runs: int) -> None:
    times: dict[str, list[float]] = {"plain": [], "secure": []}
    for k in range(runs):  # interleaved: a slow spell of a shared machine falls on both
        times["plain"].append(negotiation_s(scenario, folder / f"plain-{k}", None))
        times["secure"].append(negotiation_s(scenario, folder / f"secure-{k}", secure))
    plain, secured = (float(np.median(times[name])) for name in ("plain", "secure"))
    print(f"negotiation of {scenario.name}, median of {runs}: plain {plain:.3f} s, secure {secured:.3f} s, "
          f"ratio {secured / plain:.2f} (goal <= 1.2)")


def main(count: int, scenario: Path, runs: int) -> None:
    with tempfile.TemporaryDirectory(prefix="vantage-bench-bus-") as folder:
        secure = Path(folder) / "tls"
        write_session_dir(secure, [camera.id for camera in load_scenario(scenario).cameras])
        plain = round_trips(count, None)
        secured = round_trips(count, secure)
        print_messages(plain, secured)
        bus, endpoint = start_bus()
        try:
            bench_scene(endpoint, scenario)
        finally:
            bus.stop()
        bench_negotiation(scenario, Path(folder), secure, runs)


if __name__ == "__main__":
    exit_on_sigterm(EXIT_TERMINATED)  # a SIGTERM unwinds through the finally blocks that stop every child
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--messages", type=int, default=2000)
    parser.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "multi_target_3cams.yaml")
    parser.add_argument("--runs", type=int, default=5, help="negotiations of each kind, plain and secure")
    parser.add_argument("--echo", help=argparse.SUPPRESS)
    parser.add_argument("--secure", help=argparse.SUPPRESS)
    arguments = parser.parse_args()
    if arguments.echo:
        echo(arguments.echo, config_path(arguments.secure, "cam-2") if arguments.secure else None)
    else:
        main(arguments.messages, arguments.scenario, arguments.runs)
