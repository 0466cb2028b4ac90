"""The buffer of messages of rounds not played yet (agents/round_buffer.py): what it gives back and in what
order, and its index of who sent a status of a round, against a pass over what it holds."""
from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from agents.round_buffer import RoundBuffer
from protocol.messages import ACK, ALU, FP, NAK, STATUS_TYPES, TERM, Envelope

CONTENTS = {"ALU": ALU(position=(0.0, 0.0, 1.0), adjusted_utility=1.0, contribution=1.0, gain=0.0),
            "FP": FP(position=(0.0, 0.0, 1.0)), "TERM": TERM(position=(0.0, 0.0, 1.0)),
            "ACK": ACK(in_reply_to=1), "NAK": NAK(in_reply_to=1, reason="blocked")}

messages = st.builds(lambda msg_id, sender, round_, kind: Envelope(
    msg_id=msg_id, sender=sender, receiver="*", session="s", round=round_, content=CONTENTS[kind]),
    st.integers(0, 50), st.sampled_from(["cam-1", "cam-2", "cam-3"]), st.integers(0, 4),
    st.sampled_from(sorted(CONTENTS)))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.one_of(st.tuples(st.just("add"), messages),
                          st.tuples(st.just("take"), st.none() | st.integers(0, 4)))))
def test_a_round_s_status_senders_are_those_of_the_messages_still_held(calls):
    buffer, held = RoundBuffer(), []
    for call, argument in calls:
        if call == "add":
            buffer.append(argument)
            held.append(argument)
        else:
            taken = [e for e in held if argument is None or e.round <= argument]
            held = [e for e in held if e not in taken]
            assert buffer.take(argument) == sorted(taken, key=lambda e: (e.round, e.sender, e.msg_id))
        assert list(buffer) == held
        for round_ in range(5):
            assert buffer.status_senders(round_) == {e.sender for e in held
                                                     if e.round == round_ and e.type in STATUS_TYPES}
