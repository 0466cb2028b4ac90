"""The nine message types of the negotiation (SPEC section 5, thesis 4.5.4), and the three of the
object search (SPEC section 8: LOOK, MOVE, RESULT; a searcher ends with TERM).

Every message is an :class:`Envelope` with KQML-style fields and a typed
``content``; the ``type`` field selects the content model.
"""
from __future__ import annotations

from typing import Annotated, Literal, Union

from pydantic import BaseModel, ConfigDict, Field

MAX_MESSAGE_BYTES = 1 << 20
BROADCAST = "*"

AgentId = Annotated[str, Field(min_length=1, max_length=128, pattern=r"^[A-Za-z0-9_.-]+$|^\*$")]
Coordinate = Annotated[float, Field(allow_inf_nan=False)]
Position = tuple[Coordinate, Coordinate, Coordinate]
MsgId = Annotated[int, Field(ge=0, lt=2**63)]


class _Content(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class FVL(_Content):
    """Unsolicited: the sender's intended action and what it sees from there."""

    type: Literal["FVL"] = "FVL"
    position: Position
    target: Annotated[str, Field(min_length=1, max_length=256)]
    visible: list[Annotated[int, Field(ge=0)]]
    inspected: list[Annotated[int, Field(ge=0)]]
    utility: Coordinate
    seniority: Coordinate | None = None
    """Local protocol only: the sender's seniority number, so that its neighbours need not ask for it
    (RNR/RND: a reply from every neighbour, 48 per camera on a 64-camera plant)."""
    final: bool | None = None
    """A living session's welcome from a camera that has finished (it lingers): its pose is given, and it
    waits for no one, until something makes it move again."""
    entered: bool | None = None
    """A living session: the sender (re-)entered the negotiation at this round, past every round it had
    heard: it sent no status of the rounds before, and nobody waits for those."""
    reply: bool | None = None
    """A living session: this intention answers one sent to the sender alone (a welcome, or a request
    for its pose), and is not answered in turn."""


class ALU(_Content):
    """Unsolicited: adjusted local utility and contribution of the current intention."""

    type: Literal["ALU"] = "ALU"
    position: Position
    adjusted_utility: Coordinate
    contribution: Coordinate
    gain: Coordinate = 0.0
    """Expected improvement of the sender's best alternative (eq 4.7); decides the round's mover."""
    proposal: Annotated[int, Field(ge=0)] | None = None
    """That alternative, as a row of the sender's entry's action table (local protocol, coverage mode):
    a neighbour whose own move touches none of its facets and comes nowhere near it moves in the same
    round (docs/protocol.md, "Several movers a round")."""


class FP(_Content):
    """Query: the sender wants ``position`` as its final position."""

    type: Literal["FP"] = "FP"
    position: Position
    quiet: Annotated[int, Field(ge=0, lt=2**31)] | None = None
    """Local protocol only (SPEC 6a): for how many rounds the sender and, hop by hop, the cameras around
    it have all sent FP (agents/negotiation_core.py); absent under the global protocol."""


class ACK(_Content):
    """Solicited: agreement, answering a PING or an FP."""

    type: Literal["ACK"] = "ACK"
    in_reply_to: MsgId


class NAK(_Content):
    """Solicited: disagreement with an FP or a senior's choice."""

    type: Literal["NAK"] = "NAK"
    in_reply_to: MsgId
    reason: Annotated[str, Field(max_length=1024)] = ""


class RNR(_Content):
    """Query: asks for a seniority random number."""

    type: Literal["RNR"] = "RNR"


class RND(_Content):
    """Solicited: the seniority random number answering an RNR."""

    type: Literal["RND"] = "RND"
    in_reply_to: MsgId
    value: Coordinate


class PING(_Content):
    """Query: are you alive? Answered by ACK."""

    type: Literal["PING"] = "PING"


class TERM(_Content):
    """Unsolicited: the sender stops negotiating; ``position`` is final."""

    type: Literal["TERM"] = "TERM"
    position: Position


STATUS_TYPES = ("FVL", "ALU", "FP", "TERM")
"""The types that make a camera's status of its round (of which a round waits for one per neighbour)."""

TERM_COPIES = 3
"""TERM is sent this many times, with what went out just before it: a lost TERM would pass for a crash and
nothing is resent after it."""


Seconds = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Seq = Annotated[int, Field(ge=0, lt=2**31)]
MAX_INFLUENCE = 200_000
"""Cubes one look may name: a look at the whole of a 2,000,000-cube region is beyond any sensible file."""


class LOOK(_Content):
    """Unsolicited: the sender's ``seq``-th action is this look, under way from ``start_s`` to ``end_s``
    (simulated time); ``cubes`` and ``b`` are its influence range, for the others to discount and,
    after a failure, to apply (eq 5)."""

    type: Literal["LOOK"] = "LOOK"
    seq: Seq
    position: Position
    pan: Coordinate
    tilt: Coordinate
    zoom: Annotated[int, Field(ge=0, le=64)]
    start_s: Seconds
    end_s: Seconds
    probability: Annotated[float, Field(ge=0, le=1)]
    cubes: Annotated[list[Annotated[int, Field(ge=0)]], Field(max_length=MAX_INFLUENCE)]
    b: Annotated[list[Annotated[float, Field(ge=0, le=1)]], Field(max_length=MAX_INFLUENCE)]


class MOVE(_Content):
    """Unsolicited: the sender's ``seq``-th action drives the platform to ``position``."""

    type: Literal["MOVE"] = "MOVE"
    seq: Seq
    position: Position
    start_s: Seconds
    end_s: Seconds


class RESULT(_Content):
    """Unsolicited: what the sender's look ``seq`` saw."""

    type: Literal["RESULT"] = "RESULT"
    seq: Seq
    detected: bool


Content = Annotated[Union[FVL, ALU, FP, ACK, NAK, RNR, RND, PING, TERM, LOOK, MOVE, RESULT], Field(discriminator="type")]
MESSAGE_TYPES = ("FVL", "ALU", "FP", "ACK", "NAK", "RNR", "RND", "PING", "TERM", "LOOK", "MOVE", "RESULT")


class Envelope(BaseModel):
    """One message on the bus: ``(sender, msg_id)`` identifies it uniquely."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    msg_id: MsgId
    sender: AgentId
    receiver: AgentId
    session: Annotated[str, Field(min_length=1, max_length=128, pattern=r"^[A-Za-z0-9_.-]+$")]
    round: Annotated[int, Field(ge=0)]
    content: Content

    @property
    def type(self) -> str:
        return self.content.type
