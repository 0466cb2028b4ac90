"""Camera optics: field of view and depth of field (thesis 3.2.1, 3.2.3; SPEC 3.2, 3.4)."""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class OpticsModel:
    """Derived optical quantities of one camera, metres and radians."""

    focal_length: float
    aperture: float
    image_distance: float
    image_min_dim: float
    blur_circle: float
    pixel_size: float
    min_edge_pixels: float
    width_px: int | None = None
    height_px: int | None = None

    @classmethod
    def from_spec(cls, spec) -> "OpticsModel":
        """From a scenario's ``optics`` block (scene/scenario.py ``Optics``; not imported: the scenario's
        validation asks scene/resources.py, which asks this module, what a camera can reach)."""
        return cls(**spec.model_dump())

    @property
    def fov_full_angle(self) -> float:
        """alpha = 2 atan(I_min / (2 d)), eq 3.14."""
        return 2.0 * math.atan(self.image_min_dim / (2.0 * self.image_distance))

    @property
    def focus_distance(self) -> float:
        """D = d f / (d - f), the Gaussian lens formula (eq 3.1) solved for D."""
        d, f = self.image_distance, self.focal_length
        return d * f / (d - f)

    @property
    def near(self) -> float:
        """Near limit of the depth of field, D a f / (a f + c_b (D - f))."""
        a, f, cb, big_d = self.aperture, self.focal_length, self.blur_circle, self.focus_distance
        return big_d * a * f / (a * f + cb * (big_d - f))

    @property
    def far(self) -> float:
        """Far limit, D a f / (a f - c_b (D - f)); infinite when the denominator is <= 0."""
        a, f, cb, big_d = self.aperture, self.focal_length, self.blur_circle, self.focus_distance
        denominator = a * f - cb * (big_d - f)
        return math.inf if denominator <= 0 else big_d * a * f / denominator

    @property
    def min_image_length(self) -> float:
        """Shortest image of an edge that counts as resolved, metres on the sensor."""
        return self.min_edge_pixels * self.pixel_size
