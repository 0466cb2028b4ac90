"""Scenario files (SPEC section 2): pydantic models, loading and validation.

A scenario is checked completely before anything starts; every problem
becomes one :class:`~scene.errors.InputError` naming the file, the field and
what is wrong.
"""
from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Annotated, Literal, Union

import yaml
from pydantic import Field, ValidationError, field_validator, model_validator

from scene.camera_ids import check_camera_events
from scene.datasheet import thesis_form_of
from scene.errors import InputError
from scene.fields import Finite, NonNegative, Point3, Positive, StrictModel
from scene.resources import check_candidates
from scene.events import Event
from scene.search_spec import SearchSpec

SCENE_SUFFIXES = (".obj", ".stl", ".ply", ".glb", ".gltf", ".off", ".dxf", ".step", ".stp")
DEFAULT_TARGET_PATTERN = re.compile(r"^Target\d*$")

class Transform(StrictModel):
    """Rigid transform of the whole scene: rotate about x, y, z, then translate."""

    translate: Point3 = (0.0, 0.0, 0.0)
    rotate_deg: Point3 = (0.0, 0.0, 0.0)


class SceneSpec(StrictModel):
    file: str
    targets: list[str] | None = None
    """Object names or glob patterns (``["*"]``: every object); default: every object named Target<N>."""
    units: Literal["m", "cm", "mm", "in", "ft"] | None = None
    """The length unit of a file without units (default m), applied before ``transform``."""
    transform: Transform | None = None
    weights: dict[str, NonNegative] | None = None
    """Target name -> what a square metre of it is worth in coverage mode (default 1 each): an operator's
    "this part matters twice as much"."""

    @field_validator("file")
    @classmethod
    def _known_suffix(cls, value: str) -> str:
        if not value.lower().endswith(SCENE_SUFFIXES):
            raise ValueError(f"unsupported mesh format {Path(value).suffix!r}; use one of {', '.join(SCENE_SUFFIXES)}")
        return value

    @field_validator("targets")
    @classmethod
    def _non_empty(cls, value: list[str] | None) -> list[str] | None:
        if value is not None and not value:
            raise ValueError("list is empty; leave it out to use every object named Target<N>")
        return value


class Box(StrictModel):
    min: Point3
    max: Point3

    @model_validator(mode="after")
    def _ordered(self) -> "Box":
        for axis, lo, hi in zip("xyz", self.min, self.max):
            if lo > hi:
                raise ValueError(f"min {axis} = {lo} is greater than max {axis} = {hi}")
        return self


class Optics(StrictModel):
    """Camera optics, metres (thesis 4.5.1), given in these terms or a datasheet's (scene/datasheet.py);
    ``width_px``/``height_px``, the image size, only shape the exported camera (square if not given)."""

    focal_length: Positive
    aperture: Positive
    image_distance: Positive
    image_min_dim: Positive
    blur_circle: Positive
    pixel_size: Positive
    min_edge_pixels: NonNegative = 2
    width_px: Annotated[int, Field(gt=0)] | None = None
    height_px: Annotated[int, Field(gt=0)] | None = None

    @model_validator(mode="before")
    @classmethod
    def _datasheet_form(cls, data: object) -> object:
        return thesis_form_of(data)

    @model_validator(mode="after")
    def _image_behind_focus(self) -> "Optics":
        if self.image_distance <= self.focal_length:
            raise ValueError(
                f"image_distance ({self.image_distance}) must be greater than focal_length "
                f"({self.focal_length}), or nothing is ever in focus"
            )
        return self


class CameraSpec(StrictModel):
    """A camera entry; a search scenario's entries need only ``id`` and ``count`` (its cameras are
    described by the ``search`` block)."""

    id: Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z0-9_.-]+$")]
    count: Annotated[int, Field(ge=1)] | None = None
    range_of_motion: Box | None = None
    voxel_size: Positive | None = None
    body_radius: NonNegative = 0.05
    weight: NonNegative = 1.0
    optics: Optics | None = None

INSPECTION_FIELDS = ("range_of_motion", "voxel_size", "optics")


class UtilitySpec(StrictModel):
    mode: Literal["thesis", "coverage"] = "thesis"
    beta: tuple[Finite, Finite, Finite, Finite, Finite] = (0.4, 0.15, 0.15, 0.15, 0.15)
    gamma: NonNegative = 1.0
    phi: NonNegative | None = None
    """The least worthwhile gain, utility points; unset, :func:`default_phi` of the team and mode."""
    epsilon: Annotated[float, Field(gt=0, lt=1)] = 0.1
    orientation_threshold_deg: Annotated[float, Field(ge=0, lt=90)] = 75.0
    min_separation: NonNegative = 0.3
    conflict_scale: Positive = 1.0

    @field_validator("beta")
    @classmethod
    def _weights(cls, beta: tuple[float, ...]) -> tuple[float, ...]:
        if any(b < 0 for b in beta):
            raise ValueError("weights must not be negative")
        if not math.isclose(sum(beta), 1.0, abs_tol=1e-6):
            raise ValueError(f"weights must sum to 1, they sum to {sum(beta):g}")
        return beta


class NegotiationSpec(StrictModel):
    protocol: Literal["local", "global"] = "local"
    """``global``: thesis 4.7, every camera hears every status and one camera moves a round; ``local``
    (SPEC 6a): statuses go to neighbours, every camera whose gain beats its neighbours' moves."""
    max_rounds: Annotated[int, Field(ge=1)] = 200
    timeout_s: Positive | None = None
    """The whole negotiation's wall-clock limit; unset, :func:`default_timeout` of the team (the loaded
    scenario always has a number here)."""
    liveness_timeout_s: Positive | None = None
    """Silence before a PING; 3 of it are the Zenoh lease. Unset, :func:`default_liveness` of the team."""
    start_timeout_s: Positive = 30.0
    """How long round 0 waits for a camera that no launcher reports as starting (one started by hand)."""


class _AgentFault(StrictModel):
    """A fault the launcher does to one agent's process, at a round or after some seconds."""

    agent: str
    round: Annotated[int, Field(ge=0)] | None = None
    after_s: Annotated[float, Field(ge=0)] | None = None

    @model_validator(mode="after")
    def _one_trigger(self) -> "_AgentFault":
        if (self.round is None) == (self.after_s is None):
            raise ValueError("give exactly one of round or after_s")
        return self


class KillFault(_AgentFault):
    kind: Literal["kill"]


class PauseFault(_AgentFault):
    """SIGSTOP, then SIGCONT ``seconds`` later: a process that is slow (swapped out, starved), not dead."""

    kind: Literal["pause"]
    seconds: Positive


class PartitionFault(_AgentFault):
    """The agent's link to the router cut for ``seconds``, then back (launch/relay.py): it is alive but
    unreachable, and the others neither hear it nor are heard by it."""

    kind: Literal["partition"]
    seconds: Positive


class DelayFault(StrictModel):
    kind: Literal["delay"]
    ms: tuple[Annotated[float, Field(ge=0)], Annotated[float, Field(ge=0)]]


class DropFault(StrictModel):
    kind: Literal["drop"]
    p: Annotated[float, Field(ge=0, le=1)]


class DuplicateFault(StrictModel):
    kind: Literal["duplicate"]
    p: Annotated[float, Field(ge=0, le=1)]


class RestartSceneServerFault(StrictModel):
    kind: Literal["restart-scene-server"]
    round: Annotated[int, Field(ge=0)]


Fault = Annotated[
    Union[KillFault, PauseFault, PartitionFault, DelayFault, DropFault, DuplicateFault, RestartSceneServerFault],
    Field(discriminator="kind"),
]


class ScenarioSpec(StrictModel):
    """The scenario file as written (before ``count`` expansion)."""

    name: Annotated[str, Field(min_length=1)]
    seed: Annotated[int, Field(ge=0)] = 0
    task: Literal["inspect", "search"] = "inspect"
    scene: SceneSpec
    cameras: Annotated[list[CameraSpec], Field(min_length=1)]
    utility: UtilitySpec = UtilitySpec()
    negotiation: NegotiationSpec = NegotiationSpec()
    faults: list[Fault] = []
    events: list[Event] = []
    """A living session's events (scene/events.py), each once the arrangement before it is at rest."""
    search: SearchSpec | None = None


class Camera(StrictModel):
    """One expanded camera: an entry of ``cameras`` with its final id."""

    id: str
    entry: int
    range_of_motion: Box | None
    voxel_size: float | None
    body_radius: float
    weight: float
    optics: Optics | None


class Scenario(StrictModel):
    """A validated scenario with cameras expanded and the scene path resolved."""

    spec: ScenarioSpec
    path: Path
    scene_path: Path
    cameras: tuple[Camera, ...]

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def seed(self) -> int:
        return self.spec.seed

    @property
    def utility(self) -> UtilitySpec:
        return self.spec.utility


def expand_cameras(entries: list[CameraSpec], agents: int | None = None) -> tuple[Camera, ...]:
    """``count: N`` repeats an entry as ``id-1 .. id-N``; ``agents`` overrides the first count."""
    cameras: list[Camera] = []
    for index, entry in enumerate(entries):
        count = entry.count
        if index == 0 and agents is not None:
            count = agents
        fields = entry.model_dump(exclude={"id", "count"})
        ids = [entry.id] if count is None else [f"{entry.id}-{k}" for k in range(1, count + 1)]
        cameras.extend(Camera(id=cam_id, entry=index, **fields) for cam_id in ids)
    return tuple(cameras)


def _field_path(loc: tuple) -> str:
    path = ""
    for part in loc:
        if isinstance(part, int):
            path += f"[{part}]"
        elif part in ("kill", "pause", "partition", "delay", "drop", "duplicate", "restart-scene-server", "uniform", "gaussian", "regions"):
            continue  # discriminator tags pydantic inserts into the location
        else:
            path += f".{part}" if path else str(part)
    return path or "(top level)"


def first_problem(error: ValidationError) -> tuple[str, str]:
    detail = error.errors(include_url=False)[0]
    message = detail["msg"]
    if detail["type"] == "extra_forbidden":
        message = "unknown key"
    elif message.startswith("Value error, "):
        message = message[len("Value error, "):]
    return _field_path(tuple(detail["loc"])), message


def parse_scenario(data: object, path: Path, agents: int | None = None, seed: int | None = None,
                   mode: str | None = None, protocol: str | None = None) -> Scenario:
    """Validate already-parsed YAML ``data`` read from ``path``; ``agents``/``seed``/``mode`` (utility.mode)
    and ``protocol`` (negotiation.protocol) override the file."""
    if not isinstance(data, dict):
        raise InputError(path, "(top level)", "a scenario must be a mapping of keys to values")
    if seed is not None:
        data = {**data, "seed": seed}
    if mode is not None:
        utility = data.get("utility") if isinstance(data.get("utility"), dict) else {}
        data = {**data, "utility": {**utility, "mode": mode}}
    if protocol is not None:
        negotiation = data.get("negotiation") if isinstance(data.get("negotiation"), dict) else {}
        data = {**data, "negotiation": {**negotiation, "protocol": protocol}}
    try:
        spec = ScenarioSpec.model_validate(data)
    except ValidationError as error:
        field, message = first_problem(error)
        raise InputError(path, field, message) from None
    if agents is not None and agents < 1:
        raise InputError(path, "cameras[0].count", f"--agents must be at least 1, got {agents}")
    _check_task(spec, path)
    if spec.task == "inspect":
        check_candidates(path, spec.cameras, agents)
    cameras = expand_cameras(spec.cameras, agents)
    seen: set[str] = set()
    for camera in cameras:
        if camera.id in seen:
            raise InputError(path, f"cameras[{camera.entry}].id", f"camera id {camera.id!r} is used twice")
        seen.add(camera.id)
    for index, fault in enumerate(spec.faults):
        if fault.kind in ("kill", "pause", "partition") and fault.agent not in seen:
            raise InputError(path, f"faults[{index}].agent", f"no camera {fault.agent!r}; cameras are {', '.join(sorted(seen))}")
    if spec.events and spec.task != "inspect":
        raise InputError(path, "events", "only a task: inspect scenario takes events")
    scene_path = (path.parent / spec.scene.file).resolve()
    if not scene_path.is_file():
        raise InputError(path, "scene.file", f"no such file: {scene_path}")
    defaults = {"timeout_s": default_timeout(len(cameras)), "liveness_timeout_s": default_liveness(len(cameras))}
    unset = {name: value for name, value in defaults.items() if getattr(spec.negotiation, name) is None}
    if unset:
        spec = spec.model_copy(update={"negotiation": spec.negotiation.model_copy(update=unset)})
    if spec.utility.phi is None:
        utility = spec.utility.model_copy(update={"phi": default_phi(spec.utility.mode, len(cameras))})
        spec = spec.model_copy(update={"utility": utility})
    scenario = Scenario(spec=spec, path=path, scene_path=scene_path, cameras=cameras)
    check_camera_events(scenario)
    return scenario


TIMEOUT_S = 60.0
TIMEOUT_PER_CAMERA_S = 1.0
"""A negotiation's default limit grows with the team: each camera is a process whose rounds share the
machine (a 256-camera plant on 2 cores takes ~10 s a round), and a fixed minute stopped it at round 4."""


def default_timeout(cameras: int) -> float:
    """negotiation.timeout_s of a scenario that does not set it: a minute, or a second a camera."""
    return max(TIMEOUT_S, TIMEOUT_PER_CAMERA_S * cameras)


PHI = 0.5
PHI_CAMERAS = 16
"""Coverage points are shares of the whole target area, so a fixed least gain grows, relative to what
one camera can add, with the floor: at a 256-camera plant a camera's whole share is ~0.3 points and 0.5
stopped the negotiation at its selfish start (coverage 0.677 against a 0.743 bound). Past 16 cameras the
default is 8 / N, the same twelfth of a camera's mean share that 0.5 is at 16 (the 256 plant, simulated:
0.7432 = its bound, 32 rounds; at 16 / N 0.738)."""


def default_phi(mode: str, cameras: int) -> float:
    """utility.phi of a scenario that does not set it: 0.5 points, in coverage mode less past 16 cameras
    (thesis-mode points are each camera's own: they do not thin out with the team)."""
    return PHI * min(1.0, PHI_CAMERAS / cameras) if mode == "coverage" else PHI


LIVENESS_S = 2.0
CAMERAS_PER_LIVENESS_S = 32
"""The liveness timeout grows with the team past 64 cameras (256: 8 s, a 24 s Zenoh lease): at 256 agents
on 2 cores a 6 s lease expired under the load of round 0 and every link flapped at once (rmw_zenoh's
router takes 60 s for the same reason: 100+ nodes starting together); PINGs and copies come after a
longer silence too, so a large team's slow rounds are not taken for lost messages."""


def default_liveness(cameras: int) -> float:
    """negotiation.liveness_timeout_s of a scenario that does not set it."""
    return max(LIVENESS_S, cameras / CAMERAS_PER_LIVENESS_S)


def _check_task(spec: ScenarioSpec, path: Path) -> None:
    """What each task needs beyond the common keys."""
    if spec.task == "search":
        if spec.search is None:
            raise InputError(path, "search", "a task: search scenario needs a search block (SPEC section 8)")
        return
    if spec.search is not None:
        raise InputError(path, "search", "only a task: search scenario takes a search block")
    if spec.scene.weights and spec.utility.mode != "coverage":
        raise InputError(path, "scene.weights", "target weights value covered area: they need utility.mode: "
                                                "coverage (thesis points are each camera's own)")
    for index, camera in enumerate(spec.cameras):
        for name in INSPECTION_FIELDS:
            if getattr(camera, name) is None:
                raise InputError(path, f"cameras[{index}].{name}", "field required")


def load_scenario(path: str | Path, agents: int | None = None, seed: int | None = None,
                  mode: str | None = None, protocol: str | None = None) -> Scenario:
    """Read and validate a scenario YAML file; raises :class:`InputError`."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(path, "(file)", "no such file") from None
    except (OSError, UnicodeDecodeError) as error:
        raise InputError(path, "(file)", f"cannot read: {error}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "(file)"
        raise InputError(path, where, f"not valid YAML: {getattr(error, 'problem', error)}") from None
    return parse_scenario(data, path, agents, seed, mode, protocol)


def scenario_files(folder: str | Path, task: str = "inspect") -> list[Path]:
    """The scenario files of ``task`` in ``folder`` (the bundled ones: ``scenarios/``), sorted by name."""
    paths = []
    for path in sorted(Path(folder).glob("*.yaml")):
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
        if isinstance(data, dict) and data.get("task", "inspect") == task:
            paths.append(path)
    return paths
