"""Camera optics in a datasheet's terms (sensor and lens), converted to the thesis's (SPEC 2).

    optics:
      sensor: {width_px: 2448, height_px: 2048, pixel_size: 3.45e-6}   # metres per pixel
      lens: {focal_length: 0.016, f_number: 8, focus_distance: 0.3}     # metres
      blur_pixels: 2                                                    # blur circle, pixels
      min_edge_pixels: 2

aperture = f / N, image_distance = f D / (D - f) (the Gaussian lens formula focused at D),
image_min_dim = min(width, height) x pixel, blur_circle = blur_pixels x pixel. The converted values
are what every computation uses, so a datasheet camera and its thesis-form twin are the same camera.
"""
from __future__ import annotations

from typing import Annotated

from pydantic import Field, ValidationError, model_validator

from scene.fields import NonNegative, Positive, StrictModel

DATASHEET_KEYS = frozenset({"sensor", "lens", "blur_pixels"})


class Sensor(StrictModel):
    width_px: Annotated[int, Field(gt=0)]
    height_px: Annotated[int, Field(gt=0)]
    pixel_size: Positive


class Lens(StrictModel):
    focal_length: Positive
    f_number: Positive
    focus_distance: Positive

    @model_validator(mode="after")
    def _focus_beyond_focal_length(self) -> "Lens":
        if self.focus_distance <= self.focal_length:
            raise ValueError(f"focus_distance ({self.focus_distance}) must be greater than focal_length "
                             f"({self.focal_length}): a lens cannot focus closer than its focal length")
        return self


class DatasheetOptics(StrictModel):
    sensor: Sensor
    lens: Lens
    blur_pixels: Positive = 2.0
    min_edge_pixels: NonNegative = 2.0

    def thesis_form(self) -> dict:
        """The thesis-form optics fields (metres), and the image size in pixels."""
        f, pixel = self.lens.focal_length, self.sensor.pixel_size
        return {"focal_length": f, "aperture": f / self.lens.f_number,
                "image_distance": f * self.lens.focus_distance / (self.lens.focus_distance - f),
                "image_min_dim": min(self.sensor.width_px, self.sensor.height_px) * pixel,
                "blur_circle": self.blur_pixels * pixel, "pixel_size": pixel,
                "min_edge_pixels": self.min_edge_pixels,
                "width_px": self.sensor.width_px, "height_px": self.sensor.height_px}


def thesis_form_of(data: object) -> object:
    """``data`` as given if it is not in datasheet form, else its thesis form; ValueError (one line:
    where, what) for a datasheet form that is wrong or mixed with thesis-form keys."""
    if not isinstance(data, dict) or not DATASHEET_KEYS & set(data):
        return data
    mixed = sorted(set(data) - DATASHEET_KEYS - {"min_edge_pixels"})
    if mixed:
        raise ValueError(f"give the optics in one form: {', '.join(mixed)} beside sensor/lens "
                         "(thesis form: focal_length, aperture, image_distance, ...)")
    try:
        return DatasheetOptics.model_validate(data).thesis_form()
    except ValidationError as error:
        detail = error.errors(include_url=False)[0]
        where = ".".join(str(part) for part in detail["loc"])
        message = "unknown key" if detail["type"] == "extra_forbidden" else detail["msg"].removeprefix("Value error, ")
        raise ValueError(f"{where}: {message}" if where else message) from None
