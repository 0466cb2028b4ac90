"""The local protocol (SPEC 6a) on the core, simulated: statuses to neighbours only, every camera whose
gain beats its neighbours' moves, termination decided by the cameras themselves and never early."""
from __future__ import annotations

import json
import sys
from collections import defaultdict

import numpy as np
import pytest

from agents.action_history import ActionHistory
from agents.knowledge import KnowledgeBase
from agents.mental_model import MentalModel
from agents.negotiation_core import Status
from agents.decision import evaluate_actions
import launcher
from conftest import ROOT, with_protocol
from launch.run import run
from launch.negotiation import build_result, report_outcome
from launch.simulation import Latency, Simulation
from scene.conflict import conflict
from scene.neighbours import neighbour_graph
from scene.problem import build_problem
from scene.resources import estimate_session
from scene.scenario import load_scenario, scenario_files
from test_negotiation import placement_and_counts

sys.path.insert(0, str(ROOT / "scenarios"))
from generate import write_plant  # noqa: E402

SMALL = [p for p in scenario_files(ROOT / "scenarios") if p.stem not in ("cell_16cams", "plant_16")]


def _negotiate(scenario, latency: Latency = Latency(), drop: float = 0.0, seed: int = 0):
    problem = build_problem(scenario)
    simulation = Simulation(problem, latency, drop, seed)
    finals = simulation.run()
    converged = all(f is not None and f["status"] == "final" for f in finals.values())
    result = build_result(problem, scenario, {c.id: None for c in scenario.cameras}, finals, simulation.messages,
                          converged, simulation.final_at, certified=False)
    return simulation, finals, result


@pytest.mark.parametrize("protocol", ["local", "global"])
def test_a_tie_of_gains_goes_to_the_most_senior_under_local(protocol):
    """Three bids of one gain in the last round: under local the most senior camera moves (the numbers come
    with the FVLs), not the one whose name sorts first; under global the lowest id, as thesis 4.7 has it."""
    scenario = with_protocol(load_scenario(ROOT / "scenarios" / "single_target_3cams.yaml"), protocol)
    simulation = Simulation(build_problem(scenario))
    names = sorted(simulation.agents)
    core = simulation.agents[names[0]].core
    core.peers, core.round, core.seniority = set(names[1:]), 1, 0.2
    gain = core.spec.phi + 1.0
    core.status[0] = Status("ALU", gain)
    for peer, seniority in zip(names[1:], (0.9, 0.5)):
        state = core.model.peer(peer)
        state.status[0], state.gain, state.seniority = "ALU", gain, seniority
    assert core._designated_mover() == (names[1] if protocol == "local" else names[0])
    core.model.peer(names[1]).gain = gain - 0.5  # a larger gain wins whatever the seniority
    assert core._designated_mover() == (names[2] if protocol == "local" else names[0])


def test_the_protocol_flag_overrides_the_file(tmp_path, capsys):
    """``--protocol global`` on a scenario that says nothing (local by default) negotiates as the global
    protocol does, and result.json says which protocol ran; a protocol that does not exist is one line."""
    path = ROOT / "scenarios" / "multi_target_3cams.yaml"
    assert launcher.main(["simulate", str(path), "--protocol", "global", "--out", str(tmp_path)]) == 0
    result = json.loads((tmp_path / "result.json").read_text())
    trace = (tmp_path / "trace.jsonl").read_text().splitlines()
    scenario = load_scenario(path)
    expected = {}
    for protocol in ("local", "global"):
        simulation, _, report = _negotiate(with_protocol(scenario, protocol))
        expected[protocol] = placement_and_counts(report, [json.dumps(m) for m in simulation.messages])
    assert expected["global"] != expected["local"]
    assert result["protocol"] == "global" and placement_and_counts(result, trace) == expected["global"]
    capsys.readouterr()
    assert launcher.main(["simulate", str(path), "--protocol", "gossip", "--out", str(tmp_path / "bad")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "--protocol" in lines[0] and "gossip" in lines[0], lines


@pytest.fixture(scope="module")
def row_plant_file(tmp_path_factory):
    """Four work cells in a row, two cameras each: cells 1 and 4 are two neighbour hops apart."""
    folder = tmp_path_factory.mktemp("row")
    (folder / "scenes").mkdir()
    return folder / f"{write_plant(folder, folder / 'scenes', 1, 4, per_cell=2, voxel=1.0)}.yaml"


@pytest.fixture(scope="module")
def row_plant(row_plant_file):
    return with_protocol(load_scenario(row_plant_file), "local")


@pytest.mark.parametrize("path", SMALL, ids=[p.stem for p in SMALL])
@pytest.mark.parametrize("mode", ["thesis", "coverage"])
def test_local_ends_where_global_does_or_better(path, mode):
    """On every small bundled scenario (one neighbourhood each): converged, invariants, coverage at least
    global's less 0.005, and no seniority queries (FVLs carry the numbers) nor FP answers (a neighbour's
    own status of the round answers an FP)."""
    scenario = load_scenario(path, mode=mode)
    _, _, local = _negotiate(with_protocol(scenario, "local"))
    _, _, global_ = _negotiate(with_protocol(scenario, "global"))
    assert local["converged"] and local["invariants"]["ok"], local["invariants"]
    assert local["coverage"]["all"] >= global_["coverage"]["all"] - 0.005
    assert not set(local["messages"]["by_type"]) & {"RNR", "RND", "ACK", "NAK"}


def test_a_row_of_cells_moves_several_cameras_a_round_and_speaks_to_neighbours_only(row_plant):
    simulation, finals, result = _negotiate(row_plant)
    assert result["converged"] and result["invariants"]["ok"], result["invariants"]
    graph = neighbour_graph(simulation.problem)
    movers = defaultdict(set)
    for m in simulation.messages:
        if m["type"] == "FVL" and m["round"] > 0 and m["receiver"] == "*":
            movers[m["round"]].add(m["sender"])
        if m["receiver"] != "*":
            assert m["receiver"] in graph.neighbours[m["sender"]], m
    assert max(len(names) for names in movers.values()) >= 2
    assert "cell4-cam-1" not in graph.neighbours["cell1-cam-1"]  # so it is a floor, not one neighbourhood
    # the last move, and the wait after it: no camera may end before the quiet has crossed the graph
    assert result["last_move_round"] == max(movers) and result["rounds"] >= max(movers) + graph.diameter
    assert all(m["type"] in ("FP", "TERM") for m in simulation.messages
               if m["receiver"] == "*" and m["round"] > max(movers))


def test_over_zenoh_a_camera_hears_its_neighbours_only(row_plant_file, tmp_path, shared_bus):
    """Real processes: the router sends a camera's statuses to its neighbours' subscribers only (keys
    ``msg/near/<entry>/<sender>``), so no camera sets aside a message (``ignored`` 0; with every status to
    all, the eight cameras set aside 71 between them), and the run is its simulation."""
    assert load_scenario(row_plant_file).spec.negotiation.protocol == "local"  # the default
    assert run(str(row_plant_file), out=str(tmp_path / "real"), connect=shared_bus) == 0
    assert launcher.main(["simulate", str(row_plant_file), "--out", str(tmp_path / "sim")]) == 0
    real, simulated = (json.loads((tmp_path / name / "result.json").read_text()) for name in ("real", "sim"))
    assert real["converged"] and real["invariants"]["ok"], real["invariants"]
    assert real["messages"]["ignored"] == 0 and simulated["messages"]["ignored"] == 0
    traces = [(tmp_path / name / "trace.jsonl").read_text().splitlines() for name in ("real", "sim")]
    assert placement_and_counts(real, traces[0]) == placement_and_counts(simulated, traces[1])


def test_the_access_list_of_a_secure_session_follows_the_neighbour_graph(row_plant_file, tmp_path, capsys):
    """``vantage certs``: a camera of the first cell may listen to the groups of cells 1 to 3 (its
    neighbours) and of unknown entries, never to cell 4's, and broadcast to its own cell's group alone."""
    assert launcher.main(["certs", str(tmp_path / "tls"), "--scenario", str(row_plant_file)]) == 0
    acl = json.loads((tmp_path / "tls" / "router.json5").read_text())["access_control"]
    rules = {rule["id"]: rule["key_exprs"] for rule in acl["rules"]}
    assert rules["cell1-cam-1/listen"] == ["vantage/*/msg/cell1-cam-1/*"] + [
        f"vantage/*/msg/near/{group}/*" for group in ("0", "1", "2", "any")]
    assert rules["cell1-cam-1/send"] == ["vantage/*/msg/*/cell1-cam-1", "vantage/*/msg/near/0/cell1-cam-1"]
    assert rules["cell4-cam-2/listen"][1:] == [f"vantage/*/msg/near/{group}/*" for group in ("1", "2", "3", "any")]


def held_bytes(kb: KnowledgeBase) -> int:
    """What a coverage-mode knowledge base holds once it has been summed over and asked what it reaches
    (a round and a pair move)."""
    kb.inspected.dot(kb.frame_values)
    if hasattr(kb.inspected, "packed"):
        held = [kb.inspected.packed, kb.inspected.column_rows, kb.inspected.column_offsets]
    else:
        held = [kb.inspected.offsets, kb.inspected.bits, kb.frame_values]
    return sum(a.nbytes for a in [*held, kb.frame, kb.inspected.any_rows, kb.candidates])


def test_the_memory_check_counts_what_the_agents_of_a_plant_hold(row_plant):
    """Coverage mode: an agent holds the inspected facets of its neighbours' entries only, in the smaller
    layout (the plant's are sparse), no visibility table: the estimate is what its knowledge bases hold,
    to the byte, and under global (every entry) it is more."""
    problem = build_problem(row_plant)
    near = neighbour_graph(problem).entries
    local, global_ = estimate_session(problem, near), estimate_session(problem)
    held = [KnowledgeBase.of_entry(problem, entry) for entry in near[0]]
    assert all(kb.visible is None and kb.mu is None and not hasattr(kb.inspected, "packed") for kb in held)
    assert local.held_bytes[0] == sum(held_bytes(kb) for kb in held) < global_.held_bytes[0]
    assert local.agent_bytes < global_.agent_bytes
    assert local.table_bytes[0] == problem.inspected_rows(0).nbytes


def test_no_camera_ends_while_one_alone_could_still_gain(row_plant):
    """Never early: in the final arrangement no camera has a move of its own that gains more than phi,
    given its neighbours where they ended (coverage mode: the utility depends on neighbours only)."""
    simulation, finals, _ = _negotiate(row_plant)
    graph = neighbour_graph(simulation.problem)
    spec = row_plant.utility
    radius = max(c.body_radius for c in row_plant.cameras)
    for camera in row_plant.cameras:
        core = simulation.agents[camera.id].core
        model = MentalModel(core.kb.targets.n_vertices, core.kb.targets.n_faces)
        for peer in graph.neighbours[camera.id]:  # where each neighbour ended, from its own table
            kb, action = simulation.agents[peer].core.kb, finals[peer]["action"]
            model.intend(peer, kb.position(action), kb.target_name(action), kb.reported_vertices(action),
                         kb.facets_of(action))
        evaluation = evaluate_actions(core.kb, model, ActionHistory(), spec, camera.body_radius, radius,
                                      len(graph.neighbours[camera.id]) + 1)
        best = evaluation.best()
        mine = finals[camera.id]["action"]
        assert evaluation.utility[best] - evaluation.utility[mine] <= spec.phi + 1e-9, camera.id


def test_lossy_reordering_links_end_on_the_clean_placement_or_say_they_did_not(row_plant):
    """30% of deliveries lost, latencies that reorder: each round of 8 cameras waits for the repair of a
    lost status (a pull half a liveness timeout after the evidence), so rounds take seconds: the
    negotiation is given 10 virtual minutes. A run that ends either ends on the clean placement with the
    invariants holding, or says it did not converge: never a wrong arrangement called converged.
    Measured on these 8 seeds: all 8 clean. Before finished cameras lingered (NegotiationCore's Leave), 3:
    in the other 5 a TERM and both its copies were lost (2.7% a link at 30%) and the camera's token went
    before a neighbour had it, so the neighbour dropped it and ended without it (an agreement violation,
    caught). The global protocol on the same seeds: 5 clean, 1 caught violation, 2 not ended in 10
    minutes (before: 3, 2, 3)."""
    clean = {n: f["position"] for n, f in _negotiate(row_plant)[1].items()}
    negotiation = row_plant.spec.negotiation.model_copy(update={"timeout_s": 600.0})
    slow = row_plant.model_copy(update={"spec": row_plant.spec.model_copy(update={"negotiation": negotiation})})
    converged = 0
    for seed in range(8):
        _, finals, result = _negotiate(slow, Latency(5.0, 300.0), 0.3, seed)
        if report_outcome(result, finals, result["converged"], quiet=True):
            converged += 1
            assert {n: f["position"] for n, f in finals.items()} == clean
        else:
            assert not result["converged"]
    assert converged == 8


def test_the_same_seed_gives_the_same_trace(row_plant):
    first, _, _ = _negotiate(row_plant, Latency(5.0, 50.0), 0.2, 3)
    second, _, _ = _negotiate(row_plant, Latency(5.0, 50.0), 0.2, 3)
    assert first.messages == second.messages


def test_facets_a_still_neighbour_holds_do_not_entangle_two_bids():
    """My move and a neighbour's that share only facets a third camera inspects and keeps (it sent FP)
    cannot change each other's gains: both bids may win. Once the third camera bids too, they are
    entangled again."""
    scenario = with_protocol(load_scenario(ROOT / "scenarios" / "multi_target_3cams.yaml", mode="coverage"), "local")
    simulation = Simulation(build_problem(scenario))
    me, peer_id, still_id = sorted(simulation.agents)
    core = simulation.agents[me].core
    kb = core.kb
    facets = [set(kb.facets_of(a).tolist()) for a in range(kb.n_actions)]
    rng = np.random.default_rng(0)
    for a, b, c, d in rng.integers(0, kb.n_actions, size=(200_000, 4)):
        shared = (facets[a] | facets[b]) & (facets[c] | facets[d])
        if shared and shared <= facets[c] and not (facets[b] | facets[a]) & facets[d] \
                and not conflict(kb.position(b), kb.position(d), core.camera.body_radius, core.camera.body_radius,
                                 core.spec.min_separation):
            break
    else:
        pytest.fail("no four actions of the kind in the table")
    core.peers, core.round, core.action = {peer_id, still_id}, 2, int(a)
    core.status[1] = Status("ALU", core.spec.phi + 1.0, int(b))
    for name, action, status in ((peer_id, c, "ALU"), (still_id, c, "FP")):
        state = core.model.peer(name)
        core.model.intend(name, kb.position(action), kb.target_name(action), kb.reported_vertices(action),
                          kb.facets_of(action))
        state.status[1], state.gain, state.proposal = status, core.spec.phi + 2.0, int(d)
    assert core._entangled_bids(int(b)) == []
    core.model.peer(still_id).status[1] = "ALU"  # it bids: it may move, and its facets count again
    assert peer_id in dict(core._entangled_bids(int(b)))


def test_the_mental_model_forgets_past_rounds_but_the_last_and_the_newest():
    model = MentalModel(n_vertices=1, n_faces=1)
    ahead, behind = model.peer("ahead"), model.peer("behind")
    ahead.status, ahead.quiet = {r: "FP" for r in range(10)}, {r: r for r in range(10)}
    behind.status = {0: "FVL", 1: "ALU", 2: "FP", 3: "FP"}  # quiet since round 3, or lost: where it stands
    model.forget_before(8)
    assert ahead.status == {8: "FP", 9: "FP"} and ahead.quiet == {8: 8, 9: 9}
    assert behind.status == {3: "FP"}
