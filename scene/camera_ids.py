"""How a camera's id names its scenario entry (``count: N`` makes ``<entry id>-1 .. -N``), and the scenario
grown by one more camera of an entry: a camera added to a running session (``add-camera``, or ``vantage
agent --id <entry id>-<k> --join`` by hand), which the others tell by its id alone. ``Scenario`` is
scene/scenario.py's, which checks its events here (no import of it: it imports this module)."""
from __future__ import annotations

import re

from scene.errors import InputError
from scene.events import AddCameraEvent, StopCameraEvent


def camera_entry(scenario, camera_id: str) -> int | None:
    """The entry of camera ``camera_id``: the scenario's, or that of the entry its id extends (``cell3-cam-5``
    of entry ``cell3-cam``); None if neither."""
    for camera in scenario.cameras:
        if camera.id == camera_id:
            return camera.entry
    for index, spec in enumerate(scenario.spec.cameras):
        found = re.fullmatch(re.escape(spec.id) + r"-([1-9][0-9]*)", camera_id)
        if found is not None:
            return index
    return None


def next_camera_id(scenario, like: str, taken: set[str] = frozenset()) -> str:
    """The id of one more camera of ``like``'s entry: ``<entry id>-<k>``, k past every camera of it and
    ``taken`` (ids already added); InputError if ``like`` is no camera."""
    entry = camera_entry(scenario, like)
    if entry is None or like not in {c.id for c in scenario.cameras} | set(taken):
        raise InputError(scenario.path, "add-camera", f"no camera {like!r}; cameras are "
                         f"{', '.join(c.id for c in scenario.cameras)}")
    stem = scenario.spec.cameras[entry].id
    used = {c.id for c in scenario.cameras} | set(taken)
    k = 1
    while f"{stem}-{k}" in used:
        k += 1
    return f"{stem}-{k}"


def with_camera(scenario, camera_id: str):
    """The scenario with camera ``camera_id`` added to the entry its id names; the same if it has it."""
    if camera_id in {c.id for c in scenario.cameras}:
        return scenario
    entry = camera_entry(scenario, camera_id)
    if entry is None:
        raise InputError(scenario.path, "cameras", f"no camera {camera_id!r}, and no entry its id extends "
                         f"(<entry id>-<n>); cameras are {', '.join(c.id for c in scenario.cameras)}")
    like = next(c for c in scenario.cameras if c.entry == entry)
    return scenario.model_copy(update={"cameras": (*scenario.cameras, like.model_copy(update={"id": camera_id}))})


def check_camera_events(scenario) -> None:
    """A scenario's camera events name cameras it has, or adds by an earlier event; InputError if not."""
    present = {c.id for c in scenario.cameras}
    added: set[str] = set()
    for index, event in enumerate(scenario.spec.events):
        if isinstance(event, StopCameraEvent):
            if event.camera not in present:
                raise InputError(scenario.path, f"events[{index}].camera", f"no camera {event.camera!r} at this "
                                 f"point; cameras are {', '.join(sorted(present))}")
            present.discard(event.camera)
        elif isinstance(event, AddCameraEvent):
            if event.like not in present | added:
                raise InputError(scenario.path, f"events[{index}].like", f"no camera {event.like!r}")
            name = next_camera_id(scenario, event.like, added)
            added.add(name)
            present.add(name)
