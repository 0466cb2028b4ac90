"""What an event costs a living session, against a fresh run of the changed scene in the same invocation.

    .venv/bin/python bench/events.py [--sim 1024] [--real 64]

For each simulated plant (bench/simulate.py's plant floors), the session is negotiated to rest, then: a
fixture of a middle cell moved 0.4 m and turned 25 degrees, that cell's part made worth 3 a square metre,
one camera stopped, one camera added, each applied once the session is at rest again. Printed per event: messages and their share of a fresh run's
(goal for the fixture <= 5%), whether every camera that sent anything lies within two neighbour hops of
the cameras whose tables changed (``2-hop``), the coverage over a fresh run's (>= 0.99; for the stop, a
fresh run with one camera less), and for the added camera whether only it and its neighbours moved. For
the real plant (``vantage run --stay`` as processes, ``vantage event``), the same for the moved fixture,
with the seconds from the event (``vantage event``'s start) to the new arrangement (result.json's next
revision) against a fresh ``vantage run``'s wall time (goal <= 10%), and the part of them after the scene
server announced the revision; for the weight the same seconds and the weighted coverage against a fresh
run of the weighted scene; for the stopped camera the coverage against a fresh run without it.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from simulate import make_plant  # noqa: E402

FIXTURE_MOVE = {"translate": (0.4, -0.3, 0.0), "rotate_deg": (0.0, 0.0, 25.0)}
WEIGHT = 3.0
"""The middle cell's part made worth this much a square metre (every target starts at 1)."""


def middle_cell(cameras: int) -> int:
    """The number of a cell in the middle of the plant floor (cells are numbered row by row from 1)."""
    side = int(round((cameras / 4) ** 0.5))
    return (side // 2) * side + side // 2 + 1


def within_hops(graph, cameras: set[str], hops: int) -> set[str]:
    reached = set(cameras)
    for _ in range(hops):
        reached |= {n for c in reached for n in graph.neighbours[c]}
    return reached


def _result(problem, finals: dict, messages: list) -> dict:
    from launch.negotiation import build_result

    ids = [c.id for c in problem.scenario.cameras]
    return build_result(problem, problem.scenario, dict.fromkeys(ids), finals, messages, True, 0.0)


def _fresh(problem) -> tuple[dict, object, float]:
    from launch.simulation import Latency, Simulation

    started = time.perf_counter()
    simulation = Simulation(problem, Latency(1.0, 0.5), 0.0, 1)
    finals = simulation.run()
    return _result(problem, finals, simulation.messages), simulation, time.perf_counter() - started


def _applied(simulation, event) -> tuple[dict, list, dict, float]:
    """Apply ``event`` to a session at rest, on to rest again: (its record, the messages it cost, the
    result, the virtual seconds it took)."""
    before, at = len(simulation.messages), simulation.now
    record = simulation.apply(event)
    finals = simulation.resume()
    return record, simulation.messages[before:], _result(simulation.problem, finals, simulation.messages), \
        simulation.now - at


def simulated(cameras: int) -> None:
    from launch.simulation import Latency, Simulation
    from scene.events import AddCameraEvent, MoveEvent, StopCameraEvent, WeightEvent
    from scene.problem import build_problem
    from scene.revision import revise
    from scene.scenario import load_scenario

    with tempfile.TemporaryDirectory() as folder:
        problem = build_problem(load_scenario(make_plant(Path(folder), cameras, "local")))
        problem.agents_tables()
    started = time.perf_counter()
    session = Simulation(problem, Latency(1.0, 0.5), 0.0, 1, stay=True)
    session.run()
    print(f"simulated plant of {cameras}: negotiated to rest in {time.perf_counter() - started:.1f} s wall, "
          f"{len(session.messages)} messages", flush=True)

    cell = middle_cell(cameras)
    move = MoveEvent(kind="move", object=f"Fixture{cell}", **FIXTURE_MOVE)
    record, sent, living, virtual_s = _applied(session, move)
    fresh, run, _ = _fresh(revise(problem, move, 1).problem)
    changed = {c.id for c in problem.scenario.cameras if c.entry in record["changed_entries"]}
    senders = {m["sender"] for m in sent}
    print(f"  move Fixture{cell}: {len(sent)} messages = {len(sent) / len(run.messages):.2%} of a fresh run's "
          f"{len(run.messages)} (goal <= 5%); {len(senders)} senders, 2-hop {senders <= within_hops(session.graph, changed, 2)} "
          f"({len(changed)} cameras' tables changed); coverage {living['coverage']['all']:.4f} / fresh "
          f"{fresh['coverage']['all']:.4f} = {living['coverage']['all'] / fresh['coverage']['all']:.4f} (goal >= 0.99); "
          f"{virtual_s:.2f} s virtual against the fresh run's {run.final_at:.2f} s; invariants {living['invariants']['ok']}",
          flush=True)

    weigh = WeightEvent(kind="weight", target=f"Target{cell}", weight=WEIGHT)
    record, sent, living, _ = _applied(session, weigh)
    fresh, run, _ = _fresh(session.problem)
    told, senders = set(record["cameras"]), {m["sender"] for m in sent}
    print(f"  weigh Target{cell} at {WEIGHT:g}: {len(told)} of {len(session.agents)} cameras told, {len(sent)} messages = "
          f"{len(sent) / len(run.messages):.2%} of a fresh run's {len(run.messages)}; senders all told {senders <= told}; "
          f"weighted coverage {living['weighted_coverage']:.4f} / fresh {fresh['weighted_coverage']:.4f} = "
          f"{living['weighted_coverage'] / fresh['weighted_coverage']:.4f}; invariants {living['invariants']['ok']}",
          flush=True)

    gone = f"cell{cell}-cam-1"
    _, sent, living, _ = _applied(session, StopCameraEvent(kind="stop", camera=gone))
    fewer = dataclasses.replace(session.problem, scenario=session.problem.scenario.model_copy(
        update={"cameras": tuple(c for c in session.problem.scenario.cameras if c.id != gone)}))
    fresh, run, _ = _fresh(fewer)
    print(f"  stop {gone}: {len(sent)} messages = {len(sent) / len(run.messages):.2%} of a fresh run's; senders all "
          f"its neighbours {({m['sender'] for m in sent} <= set(session.graph.neighbours[gone]))}; coverage "
          f"{living['coverage']['all']:.4f} / fresh without it {fresh['coverage']['all']:.4f} = "
          f"{living['coverage']['all'] / fresh['coverage']['all']:.4f} (goal >= 0.99); invariants "
          f"{living['invariants']['ok']}", flush=True)

    places = {name: tuple(a.final["position"]) for name, a in session.agents.items() if a.final and a.alive}
    record, sent, living, _ = _applied(session, AddCameraEvent(kind="add-camera", like=f"cell{cell}-cam-2"))
    added = record["cameras"][0]
    moved = {name for name, a in session.agents.items()
             if a.final and a.alive and name in places and tuple(a.final["position"]) != places[name]}
    print(f"  add {added}: {len(sent)} messages; it is final {session.agents[added].final['status'] == 'final'}; "
          f"{len(moved)} others moved, all its neighbours {moved <= set(session.graph.neighbours[added])}; "
          f"invariants {living['invariants']['ok']}", flush=True)


def _vantage(*args: str, timeout_s: float = 1800.0) -> subprocess.CompletedProcess:
    from launch.process import vantage_command

    return subprocess.run(vantage_command(*args), capture_output=True, text=True, timeout=timeout_s)


def _revisions(out: Path) -> list:
    try:
        return json.loads((out / "result.json").read_text()).get("revisions", [])
    except (OSError, ValueError):
        return []


def _wait(condition, timeout_s: float):
    deadline = time.monotonic() + timeout_s
    while not (value := condition()):
        if time.monotonic() > deadline:
            raise TimeoutError("the session did not come to rest")
        time.sleep(0.05)
    return value


def _scenario_of(problem, folder: Path, name: str, cameras=None) -> Path:
    """A scenario file of ``problem``'s scene as it is now (its objects written out), ``cameras`` kept."""
    import yaml

    sys.path.insert(0, str(ROOT / "scenarios"))
    from generate import write_obj

    scene = folder / f"{name}.obj"
    write_obj(scene, {obj.name: obj.mesh for obj in problem.scene.objects})
    data = yaml.safe_load(Path(problem.scenario.path).read_text())
    data["scene"] = {**data["scene"], "file": str(scene), "targets": list(problem.scene.targets.names)}
    weights = {name: w for name, w in problem.scene.targets.weight_of().items() if w != 1.0}
    if weights:
        data["scene"]["weights"] = weights
    if cameras is not None:
        data["cameras"] = cameras
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _fresh_real(scenario: Path, out: Path) -> tuple[dict, float]:
    started = time.monotonic()
    done = _vantage("run", str(scenario), "--out", str(out))
    if done.returncode != 0:
        raise RuntimeError(f"fresh run of {scenario} failed: {done.stderr[-500:]}")
    return json.loads((out / "result.json").read_text()), time.monotonic() - started


def _timed_event(bus: tuple, out: Path, *event: str) -> tuple[dict, float, float, list]:
    """``vantage event`` to a session at rest, on to its next arrangement: (that revision of result.json, the
    seconds from the command's start, those after the scene server announced the revision, the messages)."""
    before = _revisions(out)
    started = time.monotonic()
    done = _vantage("event", *bus, *event)
    if done.returncode != 0:
        raise RuntimeError(done.stderr)
    announced = time.monotonic()  # the command returns once the scene server has announced the revision
    latest = _wait(lambda: (r := _revisions(out)) and len(r) > len(before) and r[-1], 600)
    ended = time.monotonic()
    trace = [json.loads(line) for line in (out / "trace.jsonl").read_text().splitlines()]
    return latest, ended - started, ended - announced, trace[before[-1]["messages"]:latest["messages"]]


def real(cameras: int) -> None:
    from launch.process import ChildProcess, start_bus, vantage_command
    from scene.events import MoveEvent, WeightEvent
    from scene.neighbours import neighbour_graph
    from scene.problem import build_problem
    from scene.revision import revise
    from scene.scenario import load_scenario

    folder = Path(tempfile.mkdtemp(prefix="vantage-events-"))
    scenario = make_plant(folder, cameras, "local")
    problem = build_problem(load_scenario(scenario))
    problem.agents_tables()
    graph = neighbour_graph(problem)
    cell = middle_cell(cameras)
    move = MoveEvent(kind="move", object=f"Fixture{cell}", **FIXTURE_MOVE)
    revision = revise(problem, move, 1)
    weighed = revise(revision.problem, WeightEvent(kind="weight", target=f"Target{cell}", weight=WEIGHT), 2)
    bus, endpoint = start_bus()
    out, stderr, session = folder / "living", folder / "living.err", "bench-events"
    on_bus = ("--session", session, "--connect", endpoint)
    launcher = ChildProcess(vantage_command("run", str(scenario), "--stay", *on_bus, "--out", str(out)), "run",
                            stderr=stderr.open("w"))
    try:
        _wait(lambda: "the session stays" in stderr.read_text(), 1800)
        second, event_s, after_s, sent = _timed_event(on_bus, out, "move", move.object, "--translate",
                                                      ",".join(map(str, move.translate)),
                                                      "--rotate-deg", ",".join(map(str, move.rotate_deg)))
        third, weight_s, _, weight_sent = _timed_event(on_bus, out, "weight", f"Target{cell}", f"{WEIGHT:g}")
        gone = f"cell{cell}-cam-1"
        stopped = _vantage("event", *on_bus, "stop", gone)
        fourth = _wait(lambda: (r := _revisions(out)) and len(r) >= 4 and r[-1], 600) if stopped.returncode == 0 else None
        _vantage("stop", *on_bus)
        launcher.popen.wait(120)
    finally:
        launcher.stop()
        bus.stop()
    fresh, fresh_s = _fresh_real(_scenario_of(revision.problem, folder, "moved"), folder / "fresh")
    changed = {c.id for c in problem.scenario.cameras if c.entry in revision.changed}
    senders = {m["sender"] for m in sent}
    print(f"real plant of {cameras}: move {move.object}: {len(sent)} messages = {len(sent) / fresh['messages']['total']:.2%} "
          f"of a fresh run's {fresh['messages']['total']} (goal <= 5%); 2-hop {senders <= within_hops(graph, changed, 2)}; "
          f"{event_s:.1f} s from the event to the new arrangement = {event_s / fresh_s:.1%} of a fresh run's "
          f"{fresh_s:.1f} s (goal <= 10%), {after_s:.1f} s of it after the revision was announced; coverage {second['coverage']:.4f} / fresh {fresh['coverage']['all']:.4f} = "
          f"{second['coverage'] / fresh['coverage']['all']:.4f} (goal >= 0.99); invariants {second['invariants']['ok']}",
          flush=True)
    heavier, heavier_s = _fresh_real(_scenario_of(weighed.problem, folder, "weighed"), folder / "weighed")
    print(f"  weigh Target{cell} at {WEIGHT:g}: {len(weight_sent)} messages; {weight_s:.1f} s to the new arrangement = "
          f"{weight_s / heavier_s:.1%} of a fresh run's {heavier_s:.1f} s; weighted coverage "
          f"{third['weighted_coverage']:.4f} / fresh {heavier['weighted_coverage']:.4f} = "
          f"{third['weighted_coverage'] / heavier['weighted_coverage']:.4f}; invariants {third['invariants']['ok']}",
          flush=True)
    if fourth is not None:
        spec = json.loads(json.dumps(load_scenario(scenario).spec.model_dump(mode="json")))["cameras"]
        entries = {c.entry: c for c in problem.scenario.cameras}
        for index, entry in enumerate(spec):
            if entries[index].id.startswith(f"cell{cell}-cam"):
                entry["count"] -= 1  # the stopped camera is that entry's first: a fresh run of the others
        fewer, _ = _fresh_real(_scenario_of(weighed.problem, folder, "fewer", spec), folder / "fewer")
        print(f"  stop {gone}: {fourth['messages'] - third['messages']} messages; weighted coverage "
              f"{fourth['weighted_coverage']:.4f} / fresh with one camera less {fewer['weighted_coverage']:.4f} = "
              f"{fourth['weighted_coverage'] / fewer['weighted_coverage']:.4f} (goal >= 0.99); invariants "
              f"{fourth['invariants']['ok']}", flush=True)


def main(sims: list[int], reals: list[int]) -> None:
    for cameras in sims:
        simulated(cameras)
    for cameras in reals:
        real(cameras)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sim", type=int, nargs="*", default=[1024], help="simulated plant sizes (16, 64, 256, 1024)")
    parser.add_argument("--real", type=int, nargs="*", default=[64], help="plant sizes run as real processes")
    arguments = parser.parse_args()
    main(arguments.sim, arguments.real)
