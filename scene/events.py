"""Events of a living session (SPEC 6b): what changes in a running cell, as a scenario's ``events:`` list
or ``vantage event --session S ...`` gives it. Pydantic models only; scene/revision.py applies the scene's
(move, add, remove), the launcher the cameras' (stop, add-camera).

A scenario's events happen in order, each once the arrangement before it is at rest (reproducible: no
wall-clock time in a scenario file).
"""
from __future__ import annotations

from typing import Annotated, Literal, Union, get_args

from pydantic import Field

from scene.fields import NonNegative, Point3, StrictModel

Name = Annotated[str, Field(min_length=1)]


class MoveEvent(StrictModel):
    """Turn an object about the centre of its bounding box (x, then y, then z, degrees), then translate
    it (metres): what an operator means by "the fixture moved 5 cm and turned 10 degrees"."""

    kind: Literal["move"]
    object: Name
    translate: Point3 = (0.0, 0.0, 0.0)
    rotate_deg: Point3 = (0.0, 0.0, 0.0)


class AddEvent(StrictModel):
    """A new object from a mesh file (every object of the file, as one), placed by rotate then translate
    as a scenario's scene transform is; a target if ``target``."""

    kind: Literal["add"]
    object: Name
    mesh: Name
    target: bool = False
    units: Literal["m", "cm", "mm", "in", "ft"] | None = None
    translate: Point3 = (0.0, 0.0, 0.0)
    rotate_deg: Point3 = (0.0, 0.0, 0.0)


class RemoveEvent(StrictModel):
    kind: Literal["remove"]
    object: Name


class WeightEvent(StrictModel):
    """A target is worth ``weight`` a square metre from now on (coverage mode): no table changes, only what
    the cameras that can inspect it make of their actions."""

    kind: Literal["weight"]
    target: Name
    weight: NonNegative


class StopCameraEvent(StrictModel):
    """A camera leaves the cell (its agent stops); its neighbours cover what it inspected."""

    kind: Literal["stop"]
    camera: Name


class AddCameraEvent(StrictModel):
    """One more camera of an existing camera's entry (optics, range of motion): the next id of that entry."""

    kind: Literal["add-camera"]
    like: Name


SceneEvent = Union[MoveEvent, AddEvent, RemoveEvent, WeightEvent]
CameraEvent = Union[StopCameraEvent, AddCameraEvent]
SCENE_EVENTS = get_args(SceneEvent)
Event = Annotated[Union[MoveEvent, AddEvent, RemoveEvent, WeightEvent, StopCameraEvent, AddCameraEvent],
                  Field(discriminator="kind")]


def describe_event(event) -> str:
    """One line for the logs, the trace and result.json."""
    if isinstance(event, MoveEvent):
        return f"move {event.object} by {list(event.translate)} m, turn {list(event.rotate_deg)} deg"
    if isinstance(event, AddEvent):
        return f"add {'target ' if event.target else ''}{event.object} from {event.mesh}"
    if isinstance(event, RemoveEvent):
        return f"remove {event.object}"
    if isinstance(event, WeightEvent):
        return f"weigh target {event.target} at {event.weight:g}"
    if isinstance(event, StopCameraEvent):
        return f"stop camera {event.camera}"
    return f"add a camera like {event.like}"
