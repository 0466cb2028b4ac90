"""The negotiation core on the simulator's virtual clock and in-memory links (launch/simulation.py):
the protocol's rules checked in milliseconds, without processes or sleeps."""
from __future__ import annotations

from collections import defaultdict

import pytest

from conftest import ROOT, with_protocol
from agents.negotiation_core import Send
from launch.simulation import Latency, Simulation
from protocol.messages import Envelope
from protocol.transport import lease_for
from scene.evaluation import Placement
from scene.invariants import agreement_violations, arrangement_violations
from scene.camera_ids import next_camera_id
from scene.problem import build_problem
from scene.scenario import PauseFault, load_scenario, scenario_files

SMALL = [p for p in scenario_files(ROOT / "scenarios") if p.stem not in ("cell_16cams", "plant_16")]


def _simulated(path, mode: str = "thesis", latency: Latency = Latency(), drop: float = 0.0, seed: int = 0):
    """The global protocol's negotiation (the rules these tests check are its own; the local protocol's
    are tests/test_local_protocol.py's)."""
    problem = build_problem(with_protocol(load_scenario(path, mode=mode), "global"))
    simulation = Simulation(problem, latency, drop, seed)
    finals = simulation.run()
    return simulation, finals


def test_a_conflict_is_settled_by_seniority():
    """Cube, two cameras: both start at the same best viewpoint; undecided by confidence, each asks the
    other's seniority number (RNR, answered RND) and the least senior moves away."""
    simulation, finals = _simulated(ROOT / "scenarios" / "cube_two_cameras.yaml")
    messages = simulation.messages
    first = {m["sender"]: tuple(m["content"]["position"]) for m in messages if m["type"] == "FVL" and m["round"] == 0}
    assert len(set(first.values())) == 1  # the same place
    assert sorted(m["sender"] for m in messages if m["type"] == "RNR") == ["cam-1", "cam-2"]
    assert {(m["sender"], m["receiver"]) for m in messages if m["type"] == "RND"} == {("cam-1", "cam-2"), ("cam-2", "cam-1")}
    seniority = {name: agent.core.seniority for name, agent in simulation.agents.items()}
    junior = min(seniority, key=seniority.get)
    moves = [m for m in messages if m["type"] == "FVL" and m["round"] > 0]
    first_move = min(m["round"] for m in moves)
    assert {m["sender"] for m in moves if m["round"] == first_move} == {junior}  # the senior stays that round
    assert len({tuple(f["position"]) for f in finals.values()}) == 2  # and they end apart


@pytest.mark.parametrize("path", SMALL, ids=[p.stem for p in SMALL])
@pytest.mark.parametrize("mode", ["thesis", "coverage"])
def test_fp_answers_follow_the_rules(path, mode):
    """Each (asker, position of its FP) gets from each peer at most one NAK and one ACK, never a NAK after
    the ACK; every agent that sent TERM had the ACK of every other live agent for its final position."""
    simulation, finals = _simulated(path, mode, Latency(2.0, 30.0), seed=1)
    by_id = {(m["sender"], m["msg_id"]): m for m in simulation.messages}
    answers = defaultdict(list)
    for m in sorted(simulation.messages, key=lambda m: m["round"]):
        if m["type"] in ("ACK", "NAK") and (m["receiver"], m["content"]["in_reply_to"]) in by_id:
            fp = by_id[(m["receiver"], m["content"]["in_reply_to"])]
            if fp["type"] == "FP":
                answers[(fp["sender"], tuple(fp["content"]["position"]), m["sender"])].append(m["type"])
    for key, kinds in answers.items():
        assert kinds.count("ACK") <= 1 and kinds.count("NAK") <= 1, key
        assert "NAK" not in kinds[kinds.index("ACK") + 1:] if "ACK" in kinds else True, key
    for name, final in finals.items():
        assert final["status"] == "final"
        acked = {peer for (asker, position, peer), kinds in answers.items()
                 if asker == name and position == tuple(final["position"]) and "ACK" in kinds}
        assert acked == set(finals) - {name}


@pytest.mark.parametrize("name", ["multi_target_3cams", "single_target_3cams"])
def test_lost_messages_are_repaired_with_pulls_not_storms(name):
    """30% of deliveries lost: the negotiation ends where the lossless one does, with PINGs (pulls) that
    stay a fraction of the traffic. (single_target_3cams replaces its real run in tests/test_faults.py,
    whose multi_target_3cams run stays for the bus's own drops, copies and delays.)"""
    path = ROOT / "scenarios" / f"{name}.yaml"
    clean, clean_finals = _simulated(path, seed=2)
    lossy, lossy_finals = _simulated(path, drop=0.3, seed=2)
    assert {n: f["position"] for n, f in lossy_finals.items()} == {n: f["position"] for n, f in clean_finals.items()}
    pings = sum(m["type"] == "PING" for m in lossy.messages)
    assert 0 < pings < len(lossy.messages) / 2
    assert not any(m["type"] == "PING" for m in clean.messages)


def _violations(simulation: Simulation, finals: dict) -> list[str]:
    """What launch/negotiation.py checks before it calls a run converged: conflicts, poses that are not
    candidates, agents whose last view of the others is not where they ended."""
    placements = [Placement(name, tuple(f["position"]), f["target"]) for name, f in finals.items() if f]
    views = {name: f["view"] for name, f in finals.items() if f and "view" in f}
    return (arrangement_violations(simulation.problem, placements)
            + agreement_violations(views, {p.camera_id: p.position for p in placements}))


def _core_lines(caplog, word: str) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.name == "agents.negotiation_core" and r.getMessage().startswith(word)]


@pytest.mark.parametrize("mode", ["thesis", "coverage"])
@pytest.mark.parametrize("share", [0.0, 0.3, 0.6])
def test_a_camera_joining_a_running_negotiation_is_taken_in(mode, share, caplog):
    """cam-3 starts as ``vantage agent --join`` does, some way into the negotiation of the other two
    (replaces nothing: the real test of a joiner, tests/test_faults.py, is about the launcher taking in
    a process it did not start, and stays). The others welcome it (JOINED), it takes their round, and all
    three end final on an arrangement that passes the invariants."""
    caplog.set_level("INFO", logger="agents.negotiation_core")
    path = ROOT / "scenarios" / "multi_target_3cams.yaml"
    two = Simulation(build_problem(load_scenario(path, agents=2, mode=mode)), Latency(1.0, 0.5), 0.0, 1)
    two.run()  # ends at the last FINAL
    joining = Simulation(build_problem(load_scenario(path, mode=mode)), Latency(1.0, 0.5), 0.0, 1,
                         joiners={"cam-3": share * two.now})
    finals = joining.run()
    assert all(f is not None and f["status"] == "final" for f in finals.values())
    assert _violations(joining, finals) == []
    welcomed_at = [int(line.rsplit(" ", 1)[1]) for line in _core_lines(caplog, "JOINED cam-3 at round")]
    assert len(welcomed_at) == 2
    first = min(m["round"] for m in joining.messages if m["sender"] == "cam-3" and m["receiver"] == "*")
    assert first == min(welcomed_at)  # the earliest of the others' rounds (those ahead take it as past), not 0


@pytest.mark.parametrize("mode", ["thesis", "coverage"])
@pytest.mark.parametrize("latency_ms", [300.0, 800.0])
def test_a_hand_started_camera_back_from_a_long_pause_is_readmitted(mode, latency_ms, caplog):
    """Agents started by hand (no launcher vouches for a silent process), on slow links (so the others
    are still negotiating when it returns): cam-2, paused in round 1 for longer than the lease, is lost
    by the others, who go on; when it returns they take it back (READMITTED) and it answers their welcome
    with its intention: all end final on an arrangement that passes the invariants. (Before the answer,
    coverage at 800 ms never ended: the others had dropped cam-2's intention with its token and, not
    seeing it where it stood, proposed their own place there each round.) Replaces nothing: the real
    pause tests are about a launcher vouching for a stopped process, and stay."""
    caplog.set_level("INFO", logger="agents.negotiation_core")
    # the global protocol's timing: the local one ends sooner, before cam-2 is back at 300 ms, and a
    # camera that returns to a finished team is issue 30's (a durable arrangement to plan around)
    data = with_protocol(load_scenario(ROOT / "scenarios" / "multi_target_3cams.yaml", mode=mode), "global")
    lease = lease_for(data.spec.negotiation.liveness_timeout_s)
    spec = data.spec.model_copy(update={"faults": [PauseFault(kind="pause", agent="cam-2", round=1, seconds=lease + 1)]})
    problem = build_problem(data.model_copy(update={"spec": spec}))
    simulation = Simulation(problem, Latency(latency_ms, latency_ms / 2), 0.0, 1, launched=False)
    finals = simulation.run()
    assert all(f is not None and f["status"] == "final" for f in finals.values())
    assert _violations(simulation, finals) == []
    assert sorted(_core_lines(caplog, "LOST")) == ["LOST cam-2 liveliness token vanished"] * 2
    assert len(_core_lines(caplog, "READMITTED cam-2")) == 2


def test_a_camera_still_waiting_for_round_0_welcomes_a_joiner_with_its_first_intention():
    """cam-3, started by hand with --join (the scenario cam-2 was given lists two cameras), appears while
    cam-2 still waits for its round 0, so cam-2 has no intention to welcome it with: its first one goes to
    cam-3 as the welcome (the joiner waits for every peer's; without it, negotiation.start_timeout_s,
    30 s, as tests/test_faults.py's joiner did one time in three)."""
    problem = build_problem(load_scenario(ROOT / "scenarios" / "multi_target_2cams.yaml", mode="coverage"))
    core = Simulation(problem, Latency(), 0.0, 1).agents["cam-2"].core
    core.start(0.0)
    core.peer_joined("cam-1", 0.0)
    assert core.peer_joined("cam-3", 0.1) == []  # nothing to say yet
    sent = [effect for effect in core.tick(0.2) if isinstance(effect, Send)]
    welcomes = [s for s in sent if s.receiver == "cam-3"]
    assert [s.receiver for s in sent] == ["*", "cam-3"] and welcomes[0].content.type == "FVL"
    assert welcomes[0].content.position == sent[0].content.position and welcomes[0].round == 0


def test_an_answer_to_a_welcome_says_so_and_is_not_answered():
    """A welcome (a peer's intention sent to me) is answered with mine, marked reply; a reply is taken and
    never answered: two cameras that each took the other's answer for a welcome answered each other for as
    long as the run lasted (90 FVLs each way, a joiner whose first status overtook its answer)."""
    problem = build_problem(load_scenario(ROOT / "scenarios" / "multi_target_2cams.yaml", mode="coverage"))
    simulation = Simulation(problem, Latency(), 0.0, 1)
    core, peer = simulation.agents["cam-2"].core, simulation.agents["cam-1"].core
    core.start(0.0)
    core.peer_joined("cam-1", 0.0)
    core.tick(0.1)  # round 0: cam-2 has an intention
    peer.start(0.0)
    peer.peer_joined("cam-2", 0.0)
    intention = next(e for e in peer.tick(0.1) if isinstance(e, Send)).content

    def to_me(content, msg_id):
        return Envelope(msg_id=msg_id, sender="cam-1", receiver="cam-2", session="s", round=0, content=content)

    answers = [e for e in core.message(to_me(intention, 7), 0.2) if isinstance(e, Send)]
    assert [(a.receiver, a.content.type, a.content.reply) for a in answers] == [("cam-1", "FVL", True)]
    reply = intention.model_copy(update={"reply": True})
    assert [e for e in core.message(to_me(reply, 8), 0.3) if isinstance(e, Send)] == []


def test_the_cores_of_a_simulation_share_one_roster_and_a_camera_met_changes_one_core_only():
    """The team's look-ups (entry, body radius) are one roster for every core, not a copy each (N^2); a
    core that meets a camera the scenario does not list learns it alone."""
    scenario = load_scenario(ROOT / "scenarios" / "plant_16.yaml")
    simulation = Simulation(build_problem(scenario))
    first, *others = [agent.core for agent in simulation.agents.values()]
    assert all(core.entry_of is first.entry_of and core.radius_of is first.radius_of for core in others)
    newcomer = next_camera_id(scenario, first.agent_id, set(simulation.agents))
    assert first.is_neighbour(newcomer)
    assert first.entry_of[newcomer] == first.camera.entry and first.radius_of[newcomer] == first.camera.body_radius
    assert all(newcomer not in core.entry_of and newcomer not in core.radius_of for core in others)
