"""The ``search:`` block of a ``task: search`` scenario (SPEC section 8), as pydantic models.

Units are the scenario's (metres in the bundled files); angles in the file are degrees.
"""
from __future__ import annotations

from typing import Annotated, Literal, Union

from pydantic import Field, model_validator

from scene.fields import Finite, NonNegative, Point3, Positive, StrictModel

MAX_CUBES = 2_000_000
"""More cubes than this would take gigabytes of detection values per action set: refuse the file."""


class Region(StrictModel):
    min: Point3
    max: Point3

    @model_validator(mode="after")
    def _ordered(self) -> "Region":
        for axis, lo, hi in zip("xyz", self.min, self.max):
            if lo >= hi:
                raise ValueError(f"min {axis} = {lo} must be less than max {axis} = {hi}")
        return self

    def contains(self, point) -> bool:
        return all(lo <= v <= hi for lo, v, hi in zip(self.min, point, self.max))


class UniformPrior(StrictModel):
    kind: Literal["uniform"]


class GaussianPrior(StrictModel):
    """A normal density truncated to the region (the paper's eq 34)."""

    kind: Literal["gaussian"]
    mean: Point3
    sigma: tuple[Positive, Positive, Positive]


class WeightedBox(Region):
    weight: Positive = 1.0


class RegionsPrior(StrictModel):
    """Weight density ``weight`` inside each box (boxes add up where they overlap), ``background`` elsewhere."""

    kind: Literal["regions"]
    boxes: Annotated[list[WeightedBox], Field(min_length=1)]
    background: NonNegative = 0.0


Prior = Annotated[Union[UniformPrior, GaussianPrior, RegionsPrior], Field(discriminator="kind")]


class Detection(StrictModel):
    """The reference angle size <w0, h0>, its effective range [near0, far0] and the best detection probability."""

    w0_deg: Annotated[float, Field(gt=0, lt=180)]
    h0_deg: Annotated[float, Field(gt=0, lt=180)]
    near0: Positive
    far0: Positive
    peak: Annotated[float, Field(gt=0, le=1)] = 0.9
    zoom_levels: Annotated[int, Field(ge=1, le=8)] | None = None
    """Angle sizes used (eqs 26-28); default: as many as the region's depth needs."""

    @model_validator(mode="after")
    def _range(self) -> "Detection":
        if self.far0 <= self.near0:
            raise ValueError(f"far0 ({self.far0}) must be greater than near0 ({self.near0})")
        return self


class Costs(StrictModel):
    look_s: Positive = 2.0
    pan_tilt_s_per_rad: NonNegative = 1.0
    move_s_per_m: NonNegative = 5.0


class Platform(StrictModel):
    floor_grid: Positive = 0.5
    height: Positive = 1.5
    body_radius: NonNegative = 0.3


class SearchSpec(StrictModel):
    region: Region
    cube: Positive
    prior: Prior
    p_outside: Annotated[float, Field(ge=0, lt=1)] = 0.0
    target_true: Point3
    target_radius: Positive
    detection: Detection
    costs: Costs = Costs()
    budget_s: Positive = 600.0
    move_threshold: NonNegative = 0.0065
    platform: Platform = Platform()
    starts: Annotated[list[tuple[Finite, Finite]], Field(min_length=1)] | None = None
    """Floor positions (x, y) of the searchers, one per camera in order (repeated if fewer);
    default: the centre of the region."""
    sphere_divisions: Annotated[int, Field(ge=4, le=180, multiple_of=2)] = 20
    """2m of the sensed-sphere tessellation (seed section 5)."""
    strategy: Literal["greedy", "non-planning", "random"] = "greedy"

    @property
    def camera_height(self) -> float:
        """z of every searcher's camera centre: the platform's camera height above the region's floor."""
        return self.region.min[2] + self.platform.height

    @model_validator(mode="after")
    def _consistent(self) -> "SearchSpec":
        extent = [hi - lo for lo, hi in zip(self.region.min, self.region.max)]
        counts = [max(int(round(e / self.cube)), 1) for e in extent]
        if counts[0] * counts[1] * counts[2] > MAX_CUBES:
            raise ValueError(f"cube {self.cube} gives {counts[0] * counts[1] * counts[2]:,} cubes; "
                             f"at most {MAX_CUBES:,} are supported")
        if not self.region.contains(self.target_true):
            raise ValueError(f"target_true {list(self.target_true)} is outside the region")
        low_z, high_z = self.region.min[2], self.region.max[2]
        if not low_z < self.camera_height < high_z:
            raise ValueError(f"platform.height {self.platform.height} puts the camera outside the region's "
                             f"z range [{low_z}, {high_z}]")
        for k, (x, y) in enumerate(self.starts or []):
            if not self.region.contains((x, y, low_z)):
                raise ValueError(f"starts[{k}] = {[x, y]} is outside the region")
        return self
