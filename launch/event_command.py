"""``vantage event --session S KIND ...``: an event for a running (living) session. A scene event goes to
the session's scene server (scene/event_feed.py), a stop to the camera, an added camera to the session's
launcher (launch/added_cameras.py). Refused events are one line and exit 2; the session goes on unharmed."""
from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import TYPE_CHECKING

from scene.errors import InputError

if TYPE_CHECKING:
    import zenoh

COMMAND = "vantage event"
"""The file part of this command's one-line errors. Its imports wait for it to run: the parser is built
for every vantage command."""


def add_event_kinds(parser: argparse.ArgumentParser, triple, weight) -> None:
    """The kinds of event as sub-commands of ``parser``; ``triple`` parses ``x,y,z``, ``weight`` a weight."""
    kinds = parser.add_subparsers(dest="kind", required=True, metavar="KIND")
    move = kinds.add_parser("move", help="move or turn an object (about the centre of its bounding box)")
    move.add_argument("object", help="the object's name, as vantage objects lists it")
    add = kinds.add_parser("add", help="add an object from a mesh file")
    add.add_argument("object", help="the new object's name")
    add.add_argument("--mesh", required=True, help="mesh file (every object of it, as one)")
    add.add_argument("--target", action="store_true", help="the new object is a target")
    add.add_argument("--units", choices=["m", "cm", "mm", "in", "ft"], help="the file's length unit (default m)")
    for placed in (move, add):
        placed.add_argument("--translate", type=triple, default=(0.0, 0.0, 0.0), metavar="X,Y,Z", help="metres")
        placed.add_argument("--rotate-deg", type=triple, default=(0.0, 0.0, 0.0), metavar="RX,RY,RZ",
                            help="degrees about x, then y, then z")
    remove = kinds.add_parser("remove", help="remove an object")
    remove.add_argument("object")
    weigh = kinds.add_parser("weight", help="change what a square metre of a target is worth (coverage mode)")
    weigh.add_argument("target", help="the target's name")
    weigh.add_argument("weight", type=weight, help="its new weight (>= 0; every target starts at 1 or its "
                                                   "scene.weights)")
    stop = kinds.add_parser("stop", help="stop one camera (its neighbours cover what it inspected)")
    stop.add_argument("camera")
    more = kinds.add_parser("add-camera", help="one more camera like an existing one (its launcher starts it)")
    more.add_argument("--like", required=True, help="a camera whose entry (optics, range of motion) it takes")


def event_of(args: argparse.Namespace):
    """The event the command line says, validated as a scenario's would be."""
    from scene.events import AddCameraEvent, AddEvent, MoveEvent, RemoveEvent, StopCameraEvent, WeightEvent

    if args.kind == "move":
        return MoveEvent(kind="move", object=args.object, translate=args.translate, rotate_deg=args.rotate_deg)
    if args.kind == "add":
        mesh = Path(args.mesh)
        if not mesh.is_file():
            raise InputError(COMMAND, "--mesh", f"no such file: {mesh}")
        return AddEvent(kind="add", object=args.object, mesh=str(mesh.resolve()), target=args.target,
                        units=args.units, translate=args.translate, rotate_deg=args.rotate_deg)
    if args.kind == "remove":
        return RemoveEvent(kind="remove", object=args.object)
    if args.kind == "weight":
        return WeightEvent(kind="weight", target=args.target, weight=args.weight)
    if args.kind == "stop":
        return StopCameraEvent(kind="stop", camera=args.camera)
    return AddCameraEvent(kind="add-camera", like=args.like)


def send_event(session: zenoh.Session, session_id: str, event, timeout_s: float) -> str:
    """Send ``event`` to whoever applies it in session ``session_id`` and wait for the outcome; the line
    saying it. InputError if it is refused, ServiceError if nobody answers."""
    from protocol.transport import ServiceError
    from scene.events import AddCameraEvent, StopCameraEvent

    if isinstance(event, StopCameraEvent):
        return _stop_camera(session, session_id, event.camera, timeout_s)
    if isinstance(event, AddCameraEvent):
        return request_camera(session, session_id, event.like, timeout_s)
    from scene.event_feed import request_event

    from scene.client import SceneClient

    if not SceneClient(session, session_id).wait_until_up(timeout_s=1.0):
        raise InputError(COMMAND, "--session", f"no scene server in session {session_id!r}")
    notice = request_event(session, session_id, event, timeout_s)
    if notice is None:
        raise ServiceError(f"{COMMAND}: no scene server of session {session_id!r} answered within {timeout_s:g} s")
    if notice.problem is not None:
        raise InputError(COMMAND, notice.field or "event", notice.problem)
    entries = ", ".join(map(str, notice.changed_entries)) or "none"
    return (f"revision {notice.revision}: {notice.event}; camera entries whose tables changed: {entries}"
            f"{' (and the target set)' if notice.targets_changed else ''}; {notice.recomputed_candidates} "
            f"candidates computed again in {notice.seconds:.2f} s")


def request_camera(session: zenoh.Session, session_id: str, like: str, timeout_s: float) -> str:
    """Ask the session's launcher for one more camera like ``like``; the line saying which it started."""
    from launch.added_cameras import CameraAdded, CameraRequest
    from protocol import keys
    from protocol.requests import ask, new_request_id
    from protocol.transport import ServiceError
    from registry.registry import token_there

    if not token_there(session, keys.launcher(session_id)):
        raise InputError(COMMAND, "add-camera", f"no launcher in session {session_id!r} to start it: start it by "
                         "hand, vantage agent --id <entry id>-<n> --join, with the session's scenario")
    request_id = new_request_id()
    payload = CameraRequest(request=request_id, like=like).model_dump_json().encode()
    answer = ask(session, keys.add_camera(session_id), payload, request_id, keys.added(session_id), CameraAdded,
                 timeout_s)
    if answer is None:
        raise ServiceError(f"{COMMAND}: the launcher of session {session_id!r} did not answer within {timeout_s:g} s")
    if answer.problem is not None:
        raise InputError(COMMAND, "add-camera", answer.problem)
    return f"started camera {answer.camera}, like {like}, in session {session_id}"


def _stop_camera(session: zenoh.Session, session_id: str, camera: str, timeout_s: float) -> str:
    from protocol.transport import ServiceError
    from registry.arrangement import request_stop
    from registry.registry import live_agents

    if (session_id, camera) not in live_agents(session, session_id):
        raise InputError(COMMAND, "camera", f"no live camera {camera!r} in session {session_id!r}")
    request_stop(session, session_id, camera)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if (session_id, camera) not in live_agents(session, session_id, timeout_s=0.5):
            return f"stopped camera {camera}: it has left session {session_id}"
        time.sleep(0.2)
    raise ServiceError(f"{COMMAND}: camera {camera!r} was asked to stop, and is still there after {timeout_s:g} s")

