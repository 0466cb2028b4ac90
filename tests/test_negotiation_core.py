"""The negotiation core on the simulator's virtual clock and in-memory links (launch/simulation.py):
the protocol's rules checked in milliseconds, without processes or sleeps."""
from __future__ import annotations

from collections import defaultdict

import pytest

from conftest import ROOT
from launch.simulation import Latency, Simulation
from scene.problem import build_problem
from scene.scenario import load_scenario, scenario_files

SMALL = [p for p in scenario_files(ROOT / "scenarios") if p.stem not in ("cell_16cams", "plant_16")]


def _simulated(path, mode: str = "thesis", latency: Latency = Latency(), drop: float = 0.0, seed: int = 0):
    problem = build_problem(load_scenario(path, mode=mode))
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


def test_lost_messages_are_repaired_with_pulls_not_storms():
    """30% of deliveries lost: the negotiation ends where the lossless one does, with PINGs (pulls) that
    stay a fraction of the traffic."""
    path = ROOT / "scenarios" / "multi_target_3cams.yaml"
    clean, clean_finals = _simulated(path, seed=2)
    lossy, lossy_finals = _simulated(path, drop=0.3, seed=2)
    assert {n: f["position"] for n, f in lossy_finals.items()} == {n: f["position"] for n, f in clean_finals.items()}
    pings = sum(m["type"] == "PING" for m in lossy.messages)
    assert 0 < pings < len(lossy.messages) / 2
    assert not any(m["type"] == "PING" for m in clean.messages)
