"""The cameras a scenario lists, as a camera's negotiation looks them up: each one's entry, body radius
and place in the list. One roster serves every core of a simulation: a dict of the whole team in each
core made the team's memory and set-up grow with the square of it (two dicts of 4,096 cameras in each
of 4,096 cores: 33 million entries)."""
from __future__ import annotations

from dataclasses import dataclass

from scene.scenario import Scenario


@dataclass(frozen=True)
class Roster:
    """entry_of, radius_of (metres), index_of: by camera id, in the scenario's order; not to be changed
    (a core copies what it adds to: agents/negotiation_core.py ``_meet``)."""

    entry_of: dict[str, int]
    radius_of: dict[str, float]
    index_of: dict[str, int]

    @classmethod
    def of(cls, scenario: Scenario) -> "Roster":
        cameras = scenario.cameras
        return cls({c.id: c.entry for c in cameras}, {c.id: c.body_radius for c in cameras},
                   {c.id: k for k, c in enumerate(cameras)})
