"""The pydantic building blocks of the input files (scenario, search block, datasheet optics): one strict
base model and the number types their fields share.
"""
from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Point3 = tuple[Finite, Finite, Finite]


class StrictModel(BaseModel):
    """Unknown fields are errors, values are frozen once validated."""

    model_config = ConfigDict(extra="forbid", frozen=True)
