"""Messages round-trip; the decoder drops and counts everything else and never raises."""
from __future__ import annotations

import json

from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import keys
from protocol.codec import Decoder, encode, parse, to_wire
from protocol.messages import ACK, ALU, FP, FVL, NAK, PING, RND, RNR, TERM, Envelope

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
position = st.tuples(finite, finite, finite)
ids = st.lists(st.integers(min_value=0, max_value=10**6), max_size=50)
msg_id = st.integers(min_value=0, max_value=2**63 - 1)
agent = st.from_regex(r"[A-Za-z0-9_.-]{1,20}", fullmatch=True)

contents = st.one_of(
    st.builds(FVL, position=position, target=st.text(min_size=1, max_size=30), visible=ids, inspected=ids, utility=finite),
    st.builds(ALU, position=position, adjusted_utility=finite, contribution=finite),
    st.builds(FP, position=position),
    st.builds(ACK, in_reply_to=msg_id),
    st.builds(NAK, in_reply_to=msg_id, reason=st.text(max_size=100)),
    st.builds(RNR),
    st.builds(RND, in_reply_to=msg_id, value=finite),
    st.builds(PING),
    st.builds(TERM, position=position),
)
envelopes = st.builds(Envelope, msg_id=msg_id, sender=agent, receiver=st.one_of(agent, st.just("*")),
                      session=st.just("s1"), round=st.integers(min_value=0, max_value=10**6), content=contents)


@given(envelopes)
def test_every_valid_message_round_trips(envelope):
    assert parse(encode(envelope)) == envelope
    decoded = Decoder("s1").decode(encode(envelope))
    assert decoded == envelope


@given(envelopes)
def test_wire_has_type_in_the_envelope(envelope):
    wire = to_wire(envelope)
    assert list(wire) == ["msg_id", "sender", "receiver", "type", "session", "round", "content"]
    assert wire["type"] == envelope.type and "type" not in wire["content"]


@settings(max_examples=300)
@given(st.binary(max_size=2000))
def test_random_bytes_never_crash(payload):
    decoder = Decoder("s1")
    assert decoder.decode(payload) is None
    assert sum(decoder.counters().values()) == 1


def mutations():
    keys = ["msg_id", "sender", "receiver", "type", "session", "round", "content"]
    junk = st.one_of(st.none(), st.integers(), st.floats(), st.text(max_size=10), st.lists(st.integers(), max_size=3),
                     st.dictionaries(st.text(max_size=5), st.integers(), max_size=3))
    return st.tuples(st.sampled_from(keys), junk, st.booleans())


@settings(max_examples=300)
@given(envelopes, mutations(), st.integers(min_value=0, max_value=200))
def test_mutated_messages_never_crash(envelope, mutation, cut):
    wire = to_wire(envelope)
    key, value, delete = mutation
    if delete:
        wire.pop(key)
    else:
        wire[key] = value
    payload = json.dumps(wire).encode()
    decoder = Decoder("s1")
    for candidate in (payload, payload[:cut], payload[cut:]):
        decoder.decode(candidate)  # must not raise
    assert decoder.accepted + sum(decoder.counters().values()) == 3


def envelope_with(msg_id=1, session="s1", sender="cam-1"):
    return Envelope(msg_id=msg_id, sender=sender, receiver="*", session=session, round=0, content=PING())


def test_drop_reasons_are_counted():
    decoder = Decoder("s1")
    assert decoder.decode(encode(envelope_with(5))) is not None
    assert decoder.decode(encode(envelope_with(5))) is None            # repeat
    assert decoder.decode(encode(envelope_with(4))) is not None        # late, but new
    assert decoder.decode(encode(envelope_with(4))) is None            # repeat
    assert decoder.decode(encode(envelope_with(6, session="other"))) is None
    assert decoder.decode(b"{" + b" " * (1 << 20) + b"}") is None
    wire = to_wire(envelope_with(7))
    wire["type"] = "HELLO"
    assert decoder.decode(json.dumps(wire).encode()) is None
    assert decoder.decode(b"\xff\xfe") is None
    assert decoder.decode(encode(envelope_with(1, sender="cam-2"))) is not None  # order is per sender
    assert decoder.counters() == {"malformed": 1, "unknown_type": 1, "foreign_session": 1, "oversize": 1,
                                  "duplicate": 2, "impersonation": 0}
    assert decoder.accepted == 3


def test_an_envelope_claiming_another_sender_than_its_key_is_dropped():
    decoder = Decoder("s1")
    forged = encode(envelope_with(9, sender="cam-1"))
    assert decoder.decode(forged, keys.message("s1", "*", "cam-2")) is None  # cam-2 speaking for cam-1
    assert decoder.decode(forged, "vantage/s1/scene/info") is None  # not a message key at all
    assert decoder.counters()["impersonation"] == 2
    # the forgery took nothing from cam-1: its own message of that id still arrives
    assert decoder.decode(forged, keys.message("s1", "*", "cam-1")) is not None
    assert decoder.decode(encode(envelope_with(3, sender="cam-2")), keys.message("s1", "cam-1", "cam-2")) is not None
    # a neighbour's broadcast (the local protocol's key) names its sender last, as the others do
    assert keys.sender_of(keys.message("s1", "*", "cam-2", group="4")) == "cam-2"
    assert keys.sender_of("vantage/s1/msg/cam-1/extra/cam-2") is None


def test_a_sender_whose_oldest_id_never_comes_is_still_heard(monkeypatch):
    """msg_id 0 went to another camera: every later message still arrives once, however many (the window
    of ids kept above the gap is bounded; 8 here for speed, 65,536 in use), and copies are dropped."""
    import protocol.codec

    monkeypatch.setattr(protocol.codec, "MAX_PENDING_IDS", 8)
    decoder = Decoder("s1")
    assert all(decoder.decode(encode(envelope_with(i))) is not None for i in range(1, 41))
    assert decoder.decode(encode(envelope_with(40))) is None and decoder.decode(encode(envelope_with(37))) is None
    assert decoder.accepted == 40 and decoder.counters()["duplicate"] == 2
    assert len(decoder._seen["cam-1"].above) <= 8


def test_unknown_content_keys_are_rejected():
    wire = to_wire(envelope_with(1))
    wire["content"]["extra"] = 1
    decoder = Decoder("s1")
    assert decoder.decode(json.dumps(wire).encode()) is None and decoder.counters()["malformed"] == 1


def _delivered(order: list[tuple[str, str, int]], timed_between: int) -> set[tuple]:
    """What a FaultyLink (drop 0.5, no delay) lets through of the negotiation messages ``order``, sent in
    that order with ``timed_between`` timing-driven messages before each."""
    from protocol.faults import FaultyLink, LinkFaults

    through: list[tuple] = []
    link = FaultyLink(lambda key, payload: through.append(tuple(json.loads(payload))), LinkFaults(drop_p=0.5),
                      (7, 2, 1))
    try:
        for identity in order:
            for _ in range(timed_between):
                link.send("k", json.dumps(["PING"]).encode())
            link.send("k", json.dumps(list(identity)).encode(), identity)
    finally:
        link.close()
    return {t for t in through if t != ("PING",)}


def test_a_seed_drops_the_same_negotiation_messages_whatever_the_timing():
    """A loaded machine sends more PINGs and copies, and answers in another order: the negotiation
    messages that a seed drops stay the same (one stream for everything shifted them)."""
    messages = [("*", "FVL", 0), ("cam-2", "ACK", 3), ("cam-3", "ACK", 3), ("*", "FP", 3), ("cam-3", "RND", 1)]
    messages += [("*", "ALU", r) for r in range(1, 20)]
    quiet = _delivered(messages, 0)
    assert 0 < len(quiet) < len(messages)  # some dropped, some not: the test can tell
    assert _delivered(messages, 3) == quiet
    assert _delivered(list(reversed(messages)), 1) == quiet
