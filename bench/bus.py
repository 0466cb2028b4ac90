"""Bus benchmark: FVL round trips and throughput between two processes through the router, and the
scene server's batched feature throughput, each beside an in-process baseline from the same run.

    .venv/bin/python bench/bus.py [--messages 2000]
"""
from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import zenoh  # noqa: E402

from launch.process import ChildProcess, vantage_command  # noqa: E402
from protocol.codec import Decoder, encode  # noqa: E402
from protocol.messages import FVL, Envelope  # noqa: E402
from protocol.transport import client_config, exit_on_sigterm, free_endpoint  # noqa: E402
from scene.client import SceneClient  # noqa: E402
from scene.feature_table import FeatureTable  # noqa: E402
from scene.problem import build_problem  # noqa: E402
from scene.scenario import load_scenario  # noqa: E402

PING_KEY, PONG_KEY = "bench/ping", "bench/pong"


def fvl(msg_id: int) -> bytes:
    content = FVL(position=(1.0, 2.0, 3.0), target="Target1", visible=list(range(0, 1200, 3)),
                  inspected=list(range(0, 2400, 4)), utility=31.9)
    return encode(Envelope(msg_id=msg_id, sender="cam-1", receiver="*", session="bench", round=0, content=content))


def echo(endpoint: str) -> None:
    """The second process: decode every message and send it back."""
    exit_on_sigterm()
    with zenoh.open(client_config(endpoint)) as session:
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


def bench_messages(endpoint: str, count: int) -> None:
    payloads = [fvl(k) for k in range(count)]
    decoder = Decoder("bench")
    started = time.perf_counter()
    local = []
    for payload in payloads:
        t = time.perf_counter()
        decoder.decode(payload)
        local.append(time.perf_counter() - t)
    local_rate = count / (time.perf_counter() - started)
    with zenoh.open(client_config(endpoint)) as session:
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
    print(f"FVL message: {len(payloads[0])} bytes")
    print(f"round trip through the router: p50 {p50:.0f} us, p99 {p99:.0f} us   "
          f"(in-process decode: p50 {l50:.0f} us, p99 {l99:.0f} us)")
    print(f"throughput through the router and back: {rate:,.0f} msg/s   (in-process decode: {local_rate:,.0f} msg/s, "
          f"ratio {rate / local_rate:.2f})")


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


def main(count: int, scenario: Path) -> None:
    endpoint = free_endpoint()
    bus = ChildProcess(vantage_command("bus", "--listen", endpoint), "bus")
    partner = None
    try:
        bus.wait_ready(30)
        partner = ChildProcess([sys.executable, __file__, "--echo", endpoint], "echo")
        partner.wait_ready(30)
        bench_messages(endpoint, count)
        bench_scene(endpoint, scenario)
    finally:
        if partner is not None:
            partner.stop()
        bus.stop()


if __name__ == "__main__":
    exit_on_sigterm(128 + 15)  # a SIGTERM unwinds through the finally blocks that stop every child
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--messages", type=int, default=2000)
    parser.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "multi_target_3cams.yaml")
    parser.add_argument("--echo", help=argparse.SUPPRESS)
    arguments = parser.parse_args()
    if arguments.echo:
        echo(arguments.echo)
    else:
        main(arguments.messages, arguments.scenario)
