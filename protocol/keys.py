"""Zenoh key-expression layout, scoped by session id (documented in docs/protocol.md)."""
from __future__ import annotations

ROOT = "vantage"
ALL = "all"
"""Receiver segment of broadcast messages (receiver ``*`` in the envelope) under the global protocol."""
NEAR = "near"
"""Receiver segment of broadcasts under the local protocol, followed by the sender's group (its camera
entry): a camera subscribes to its neighbour entries' groups only, so the router sends it nothing else
(and a key of six chunks never meets an inbox ``msg/<id>/*``, whatever the ids)."""
ANY_GROUP = "any"
"""The group of a camera whose entry has no neighbours on record (started by hand from another scenario
file): everyone listens to it, and it listens to every group."""


def message(session: str, receiver: str, sender: str, group: str | None = None) -> str:
    """A message's key: to one receiver, to all (``*``), or, with ``group``, to the sender's neighbours."""
    if receiver != "*":
        return f"{ROOT}/{session}/msg/{receiver}/{sender}"
    return f"{ROOT}/{session}/msg/{ALL}/{sender}" if group is None else f"{ROOT}/{session}/msg/{NEAR}/{group}/{sender}"


def sender_of(key: str) -> str | None:
    """The sender segment of a message key (the last one of ``message``'s), None for another key."""
    parts = str(key).split("/")
    if len(parts) < 5 or parts[0] != ROOT or parts[2] != "msg":
        return None
    return parts[-1] if len(parts) == 5 or (len(parts) == 6 and parts[3] == NEAR) else None


def inbox(session: str, agent_id: str) -> str:
    """Messages addressed to one agent."""
    return f"{ROOT}/{session}/msg/{agent_id}/*"


def broadcasts(session: str) -> str:
    return f"{ROOT}/{session}/msg/{ALL}/*"


def groups_of(entry: int, entries: dict) -> tuple[str, list[str]]:
    """A camera's broadcast group and the groups it hears under the local protocol, from each entry's
    neighbour entries (scene/neighbours.py): its entry and theirs; ANY_GROUP for an entry not among them."""
    if entry not in entries:
        return ANY_GROUP, [str(entry)]
    return str(entry), [str(e) for e in sorted(entries[entry])]


def nearby(session: str, group: str = "*") -> str:
    """The broadcasts of one group's cameras (``*``: of every group)."""
    return f"{ROOT}/{session}/msg/{NEAR}/{group}/*"


def all_messages(session: str) -> str:
    return f"{ROOT}/{session}/msg/**"


def alive(session: str, agent_id: str = "*") -> str:
    """Liveliness token of a live agent."""
    return f"{ROOT}/{session}/alive/{agent_id}"


def record(session: str, agent_id: str = "*") -> str:
    """Queryable answering with the agent's registry record."""
    return f"{ROOT}/{session}/registry/{agent_id}"


def scene(session: str, query: str) -> str:
    """Scene-server queryables: ``info``, ``features``, ``focus``, ``collision``."""
    return f"{ROOT}/{session}/scene/{query}"


def launched(session: str, agent_id: str = "*") -> str:
    """Liveliness token a launcher holds for each agent process it started, from spawn until the process
    has exited: a peer whose own token is gone but whose process lives is unreachable (stopped, starved,
    cut off), not dead."""
    return f"{ROOT}/{session}/launched/{agent_id}"


def launcher(session: str) -> str:
    """Liveliness token of the launcher of a session, held while it holds ``launched`` tokens: without it,
    their vanishing says nothing of the processes (the launcher, or the link to it, is gone)."""
    return f"{ROOT}/{session}/launcher"


def scene_alive(session: str) -> str:
    return f"{ROOT}/{session}/scene-server"


def session_of(key: str) -> str | None:
    parts = key.split("/")
    return parts[1] if len(parts) > 2 and parts[0] == ROOT else None


def pose(session: str, agent_id: str = "*") -> str:
    """Queryable answering with a camera's pose in the session's arrangement (registry/arrangement.py):
    what a lingering camera answers for after the negotiation has ended."""
    return f"{ROOT}/{session}/pose/{agent_id}"


def stop(session: str) -> str:
    """Put by ``vantage stop``: every process of a living session ends (agents, and the launcher of
    ``vantage run --stay``)."""
    return f"{ROOT}/{session}/control/stop"


def event(session: str) -> str:
    """Put by ``vantage event`` (or a launcher, from a scenario's ``events:``): a scene event for the
    scene server to apply (scene/event_feed.py)."""
    return f"{ROOT}/{session}/control/event"


def revised(session: str) -> str:
    """Put by the scene server: each new scene revision (or a refused event), which the cameras follow."""
    return f"{ROOT}/{session}/scene/revised"


def scene_revision(session: str, number: int | None = None) -> str:
    """Liveliness token of the scene server's current revision (``number``; None: any): a camera whose
    link was down when its notice came learns of it when the tokens come back, and fetches everything."""
    return f"{ROOT}/{session}/scene-revision/{'*' if number is None else number}"


def add_camera(session: str) -> str:
    """Put by ``vantage event ... add-camera``: the session's launcher starts one more camera."""
    return f"{ROOT}/{session}/control/add-camera"


def added(session: str) -> str:
    """Put by a launcher: the camera it started for an ``add-camera`` request (or why it could not)."""
    return f"{ROOT}/{session}/control/added"
