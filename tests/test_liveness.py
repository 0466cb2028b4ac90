"""Suspicion without drops (agents/liveness.py): a peer is PINGed only after a silence that is long by
its own pace and at least the liveness timeout, then with a doubling wait; it is never dropped here."""
from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from agents.liveness import MAX_BACKOFF, PHI_SUSPECT, LivenessMonitor
from protocol.transport import RouterWatch


AWAITED = {"cam-2"}


def monitor_with_pace(gap_s: float, timeout_s: float = 1.0) -> LivenessMonitor:
    monitor = LivenessMonitor(timeout_s)
    for k in range(20):
        monitor.heard("cam-2", k * gap_s)
    return monitor


def test_a_regular_peer_is_suspected_after_phi_silence_and_not_before():
    monitor = monitor_with_pace(0.5)
    last = 19 * 0.5
    threshold = PHI_SUSPECT * 0.5 * math.log(10)  # phi = silence / (mean ln 10)
    assert monitor.due(last + threshold - 0.01, AWAITED) == []
    assert monitor.due(last + threshold + 0.01, AWAITED) == ["cam-2"]


def test_a_busy_peer_with_long_gaps_earns_a_longer_silence():
    fast, slow = monitor_with_pace(0.2), monitor_with_pace(2.0)
    for monitor, last in ((fast, 19 * 0.2), (slow, 19 * 2.0)):
        assert monitor.due(last + 5.0, AWAITED) == (["cam-2"] if monitor is fast else [])


def test_never_before_the_timeout_even_for_a_chatty_peer():
    monitor = monitor_with_pace(0.11, timeout_s=3.0)  # phi reaches 8 after ~2.0 s of silence
    last = 19 * 0.11
    assert monitor.due(last + 2.5, AWAITED) == [] and monitor.due(last + 3.01, AWAITED) == ["cam-2"]


def test_a_peer_nothing_is_awaited_from_is_never_suspected():
    monitor = monitor_with_pace(0.5)
    assert monitor.due(1000.0, set()) == [] and monitor.due(1000.0, AWAITED) == ["cam-2"]


def test_a_burst_is_one_arrival():
    monitor = LivenessMonitor(1.0)
    for k in range(50):
        monitor.heard("cam-2", 10.0 + k * 0.001)  # one round's statuses and answers
    assert len(monitor.peers["cam-2"].gaps) == 0


def test_pings_back_off_and_stop_on_any_message():
    monitor = monitor_with_pace(0.2, timeout_s=1.0)
    now, sent = 3.8 + 1.0, []
    while now < 60:
        if monitor.due(now, AWAITED):
            sent.append(now)
        now += 0.05
    waits = [b - a for a, b in zip(sent, sent[1:])]
    assert all(w2 >= w1 - 0.06 for w1, w2 in zip(waits, waits[1:]))  # non-decreasing
    assert max(waits) <= MAX_BACKOFF * 1.0 + 0.06 and len(sent) < 15
    assert "cam-2" in monitor.peers  # suspected, never dropped
    monitor.heard("cam-2", now)
    assert monitor.due(now + 0.5, AWAITED) == []


class _Session:
    """A session whose router is connected until ``gone`` is set."""

    def __init__(self):
        self.gone = False
        self.info = self

    def routers_zid(self):
        return [] if self.gone else ["router"]


def _checks(watch: RouterWatch, start: float, stop: float, every: float = 0.2) -> float | None:
    """Check the watch as a running agent does, every ``every`` s: when it first says lost (or None)."""
    now = start
    while now < stop:
        if watch.lost(now):
            return now
        now += every
    return None


def test_an_agent_paused_nearly_as_long_as_its_router_patience_does_not_give_up_when_it_runs_again():
    session = _Session()
    watch = RouterWatch(session, timeout_s=18.0)
    assert _checks(watch, 0.0, 1.0) is None
    session.gone = True  # its link expired while it was stopped, from 1.0 s to 17.5 s
    lost_at = _checks(watch, 17.5, 60.0)
    # the time it was stopped is not time without a router: the whole timeout runs from when it runs again
    assert lost_at is not None and 17.5 + 18.0 <= lost_at <= 17.5 + 18.5


def test_a_router_gone_while_the_agent_runs_is_noticed_after_the_timeout():
    session = _Session()
    watch = RouterWatch(session, timeout_s=1.0)
    assert _checks(watch, 0.0, 0.6) is None
    session.gone = True
    lost_at = _checks(watch, 0.6, 5.0)
    assert lost_at is not None and 0.8 <= lost_at - 0.6 <= 1.5


class _Bus:
    """Records what an agent sends (a stand-in for its MessageBus, which needs a router)."""

    def __init__(self):
        self.sent: list = []

    def send(self, envelope, epoch: int = 0, timed: bool = False) -> None:
        self.sent.append(envelope)

    def resend_recent(self, to: str = "*") -> None:
        self.sent.append(("copies", to))


def _envelope(sender: str, round_: int):
    from protocol.messages import ALU, Envelope

    return Envelope(msg_id=round_, sender=sender, receiver="*", session="s", round=round_,
                    content=ALU(position=(0.0, 0.0, 1.0), adjusted_utility=1.0, contribution=1.0, gain=0.0))


def test_what_a_peer_ahead_sent_is_pulled_once_a_round_and_a_merely_slow_peer_is_not_pinged():
    from agents.base import AgentBase

    agent = AgentBase("cam-1", "s", "tcp/127.0.0.1:1")
    agent.bus, agent.peers, agent.round = _Bus(), {"cam-2", "cam-3"}, 3
    agent.on_message = lambda envelope: None
    agent._receive(_envelope("cam-2", 4), 10.0)  # cam-2 is in round 4: it has my round 3 done
    agent._receive(_envelope("cam-3", 3), 10.0)  # cam-3 is in my round, just slow
    for now in (10.1, 10.2):  # not at once: a reply it sent before may still be on its way
        agent._retransmit_if_stalled(now, {"cam-2", "cam-3"}, False)
    assert not [e for e in agent.bus.sent if not isinstance(e, tuple) and e.type == "PING"]
    for now in (11.2, 11.3, 12.0):
        agent._retransmit_if_stalled(now, {"cam-2", "cam-3"}, False)
    pings = [e for e in agent.bus.sent if not isinstance(e, tuple) and e.type == "PING"]
    assert [ping.receiver for ping in pings] == ["cam-2"]
    agent.round = 4  # a new round: cam-2 is no longer ahead, nobody is pulled
    agent._retransmit_if_stalled(12.1, {"cam-2", "cam-3"}, False)
    assert [e for e in agent.bus.sent if not isinstance(e, tuple) and e.type == "PING"] == pings


def test_a_round_whose_statuses_still_arrive_sends_no_copies_and_a_stalled_one_does():
    """Copies go when nothing awaited has arrived for the wait, not by the clock from the round's start:
    a 256-camera round 0 whose statuses trickle in for seconds is slow, not stalled."""
    from agents.base import AgentBase

    agent = AgentBase("cam-1", "s", "tcp/127.0.0.1:1")  # liveness timeout 2 s: copies after 0.5 s of stall
    agent.bus, agent.peers, agent.round = _Bus(), {"cam-2", "cam-3"}, 1
    agent._retransmit_if_stalled(10.0, {"cam-2", "cam-3"}, False)  # the round begins
    for k in range(1, 20):  # something awaited arrives every 0.4 s for 7.6 s
        agent._retransmit_if_stalled(10.0 + 0.4 * k, {"cam-2", "cam-3"}, True)
    assert agent.bus.sent == []
    agent._retransmit_if_stalled(17.6 + 0.6, {"cam-3"}, False)  # then 0.6 s with nothing: cam-3 may lack mine
    assert agent.bus.sent == [("copies", "cam-3")]


def test_round_0_waits_for_every_camera_a_launcher_started_to_be_ready():
    """Under local a camera expects its neighbours only, yet it begins round 0 once every camera a
    launcher reports as started is ready: started alone, a neighbourhood negotiated on its timeout clock
    while the rest of a 256-camera plant was still starting."""
    from types import SimpleNamespace

    from agents.base import AgentBase

    agent = AgentBase("cam-1", "s", "tcp/127.0.0.1:1")
    agent.expected, agent.peers, agent.alive = {"cam-2"}, {"cam-2"}, {"cam-2"}
    agent.launched = SimpleNamespace(names=lambda: {"cam-1", "cam-2", "cam-9"})
    assert not agent.team_assembled(0.0, 1000.0)  # cam-9's process lives: waited for however long
    agent.alive.add("cam-9")  # ready (its token), though no neighbour of mine
    assert agent.team_assembled(0.0, 0.1)


class _ScanningMonitor(LivenessMonitor):
    """The monitor as it was before it kept ``calm_until``: every peer looked at on every call."""

    def due(self, now, awaited):
        self.calm_until = -math.inf
        return super().due(now, awaited)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["heard", "quiet", "due", "forget"]), st.sampled_from(["a", "b", "c"]),
                          st.floats(0.0, 3.0)), max_size=60))
def test_the_calm_bound_never_holds_back_a_ping(calls):
    """Whatever peers are heard, set quiet, forgotten or asked about, and when: the PINGs due are the ones a
    scan of every peer on every call finds (the bound only spares calls that could find none)."""
    kept, scanning = LivenessMonitor(1.0), _ScanningMonitor(1.0)
    now = 0.0
    for call, peer, step in calls:
        now += step
        for monitor in (kept, scanning):
            if call == "heard":
                monitor.heard(peer, now)
            elif call == "quiet":
                monitor.quiet_is_normal(peer, now)
            elif call == "forget":
                monitor.forget(peer)
        if call == "due":
            assert kept.due(now, {"a", "b", "c"}) == scanning.due(now, {"a", "b", "c"})
    assert kept.pings == scanning.pings
