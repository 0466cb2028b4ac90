"""Greetings sent again until heard (agents/greetings.py): when they go again, what counts as heard."""
from __future__ import annotations

from agents.greetings import MAX_TRIES, Greetings
from protocol.messages import ALU, FVL, TERM, Envelope


def _from(sender: str, receiver: str, round_: int, content) -> Envelope:
    return Envelope(msg_id=round_, sender=sender, receiver=receiver, session="s", round=round_, content=content)


FVL_CONTENT = FVL(position=(0.0, 0.0, 1.0), target="T", visible=[], inspected=[], utility=1.0)
ALU_CONTENT = ALU(position=(0.0, 0.0, 1.0), adjusted_utility=1.0, contribution=1.0, gain=0.0)


def test_an_unanswered_greeting_goes_again_after_twice_as_long_each_time_and_then_gives_up():
    greetings = Greetings(first_wait_s=3.0)
    assert greetings.sent("cam-2", now=10.0, round_=4) == 13.0
    assert greetings.due(12.9) == []
    due_at = []
    while greetings.next_due() is not None:
        now = greetings.next_due()
        if greetings.due(now):
            due_at.append(now)
    assert due_at == [13.0, 19.0, 31.0, 55.0, 103.0]  # waits of 3, 6, 12, 24, 48 s
    assert len(due_at) == MAX_TRIES - 1  # the first greeting and five more, then no more
    assert greetings.due(1e6) == []


def test_a_greeting_is_heard_by_an_answer_a_status_in_step_or_an_end_not_by_an_older_status():
    for heard in (_from("cam-2", "cam-1", 2, FVL_CONTENT),   # its intention, to me: the answer
                  _from("cam-2", "*", 4, ALU_CONTENT),       # a status of the round I greeted it at
                  _from("cam-2", "*", 1, TERM(position=(0.0, 0.0, 1.0)))):  # it has finished
        greetings = Greetings(first_wait_s=3.0)
        greetings.sent("cam-2", now=0.0, round_=4)
        greetings.heard(heard, "cam-1")
        assert greetings.next_due() is None, heard
    greetings = Greetings(first_wait_s=3.0)
    greetings.sent("cam-2", now=0.0, round_=4)
    for not_heard in (_from("cam-2", "*", 3, ALU_CONTENT),       # sent before it could have heard me
                      _from("cam-2", "cam-9", 5, FVL_CONTENT),   # to another camera
                      _from("cam-3", "cam-1", 5, FVL_CONTENT)):  # from another camera
        greetings.heard(not_heard, "cam-1")
    assert greetings.due(3.0) == ["cam-2"]
    greetings.forget("cam-2")
    assert greetings.next_due() is None
