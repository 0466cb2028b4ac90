"""The router's access-control list of a secure session (Zenoh's ``access_control``, default deny).

A client is known by its certificate's common name (mTLS). Every client may receive anything under
``vantage/**`` that its own subscriptions and queries ask for, and may ask for presence and query
the scene and the registry; what it may *send* is its role's alone:

- a camera puts only under message keys whose sender part is its id, subscribes only to its inbox and
  the broadcasts (to all; under the local protocol its neighbour entries' groups alone, protocol/keys.py),
  and declares only its own liveliness token, registry and pose queryables; it may hear ``vantage stop``
  and the scene's revisions;
- the scene server declares and answers only the scene queryables, holds its own token, hears scene events
  and announces the revisions they make;
- the launcher subscribes to every message (its recorder), holds the launcher/launched tokens, and
  alone may stop or change a living session (``vantage stop`` and ``vantage event`` with the launcher's
  certificate: the control keys are its own).

Zenoh matches a rule only when the rule's key expression includes the message's whole key
expression, so the wildcards below sit where a session id or a peer id goes (``vantage/*/...``).
"""
from __future__ import annotations

from protocol.keys import ANY_GROUP

ROUTER, SCENE_SERVER, LAUNCHER = "router", "scene-server", "launcher"
SERVICES = (ROUTER, SCENE_SERVER, LAUNCHER)

_EGRESS = ["put", "reply", "query", "declare_subscriber", "declare_queryable", "liveliness_token",
           "declare_liveliness_subscriber", "liveliness_query"]
"""What the router passes on to any client: declarations included, since a client that hears of no
matching subscriber may drop its own puts before they leave."""
_READ = ["declare_liveliness_subscriber", "liveliness_query", "query"]


def _rule(rule_id: str, messages: list[str], flow: str, key_exprs: list[str]) -> dict:
    return {"id": rule_id, "messages": messages, "flows": [flow], "permission": "allow", "key_exprs": key_exprs}


def camera_rules(camera_id: str, groups: tuple[str, list[str]] | None = None) -> list[dict]:
    """``groups``: under the local protocol, the camera's own group and the groups it hears (its entry and
    the neighbour entries, protocol/keys.py): it broadcasts to its own and subscribes to those only."""
    if groups is None:
        send, listen = [f"vantage/*/msg/*/{camera_id}"], [f"vantage/*/msg/{camera_id}/*", "vantage/*/msg/all/*"]
    else:
        own, heard = groups
        send = [f"vantage/*/msg/*/{camera_id}", f"vantage/*/msg/near/{own}/{camera_id}"]
        listen = [f"vantage/*/msg/{camera_id}/*"] + [f"vantage/*/msg/near/{g}/*" for g in sorted({*heard, ANY_GROUP})]
    return [
        _rule(f"{camera_id}/send", ["put"], "ingress", send),
        _rule(f"{camera_id}/listen", ["declare_subscriber"], "ingress", listen),
        _rule(f"{camera_id}/hear-stop", ["declare_subscriber"], "ingress",
              ["vantage/*/control/stop", "vantage/*/scene/revised"]),
        _rule(f"{camera_id}/token", ["liveliness_token"], "ingress", [f"vantage/*/alive/{camera_id}"]),
        _rule(f"{camera_id}/record", ["declare_queryable", "reply"], "ingress",
              [f"vantage/*/registry/{camera_id}", f"vantage/*/pose/{camera_id}"]),
    ]


def service_rules(name: str) -> list[dict]:
    if name == SCENE_SERVER:
        return [_rule(f"{name}/answer", ["declare_queryable", "reply"], "ingress", ["vantage/*/scene/*"]),
                _rule(f"{name}/events", ["declare_subscriber"], "ingress", ["vantage/*/control/event"]),
                _rule(f"{name}/revised", ["put"], "ingress", ["vantage/*/scene/revised"]),
                _rule(f"{name}/token", ["liveliness_token"], "ingress",
                      ["vantage/*/scene-server", "vantage/*/scene-revision/*"])]
    if name == LAUNCHER:
        return [_rule(f"{name}/record", ["declare_subscriber"], "ingress",
                      ["vantage/*/msg/**", "vantage/*/control/*", "vantage/*/scene/revised"]),
                _rule(f"{name}/control", ["put"], "ingress", ["vantage/*/control/*"]),
                _rule(f"{name}/token", ["liveliness_token"], "ingress", ["vantage/*/launched/*", "vantage/*/launcher"])]
    raise ValueError(f"no access rules for {name!r}")


def access_control(camera_ids: list[str], groups: dict[str, tuple[str, list[str]]] | None = None) -> dict:
    """The ``access_control`` section of the router's configuration for these cameras; ``groups`` (local
    protocol): each camera's own group and those it hears, so that the list follows the neighbour graph."""
    clients = [SCENE_SERVER, LAUNCHER, *camera_ids]
    own = {name: service_rules(name) for name in (SCENE_SERVER, LAUNCHER)} | {
        c: camera_rules(c, None if groups is None else groups[c]) for c in camera_ids}
    shared = [_rule("receive", _EGRESS, "egress", ["vantage/**"]), _rule("read", _READ, "ingress", ["vantage/**"])]
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": shared + [rule for rules in own.values() for rule in rules],
        "subjects": [{"id": name, "cert_common_names": [name]} for name in clients],
        "policies": [{"rules": ["receive", "read"], "subjects": clients}]
        + [{"rules": [rule["id"] for rule in rules], "subjects": [name]} for name, rules in own.items()],
    }
