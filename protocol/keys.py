"""Zenoh key-expression layout, scoped by session id (documented in docs/protocol.md)."""
from __future__ import annotations

ROOT = "vantage"
ALL = "all"
"""Receiver segment of broadcast messages (receiver ``*`` in the envelope)."""


def message(session: str, receiver: str, sender: str) -> str:
    return f"{ROOT}/{session}/msg/{ALL if receiver == '*' else receiver}/{sender}"


def sender_of(key: str) -> str | None:
    """The sender segment of a message key (the last one of ``message``'s), None for another key."""
    parts = str(key).split("/")
    return parts[4] if len(parts) == 5 and parts[0] == ROOT and parts[2] == "msg" else None


def inbox(session: str, agent_id: str) -> str:
    """Messages addressed to one agent."""
    return f"{ROOT}/{session}/msg/{agent_id}/*"


def broadcasts(session: str) -> str:
    return f"{ROOT}/{session}/msg/{ALL}/*"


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
