"""The layout of a recording (rerun blueprints), sent with it: rerun's automatic layout gave every camera
a panel of its own (multi_target_3cams: ten small panels, the 3D world a quarter of one), unusable at
16 or 64 cameras.

A negotiation: the 3D world as the main view; beside it every camera's utility in one time series,
coverage and the global utility in another, and the messages as a text log; below, the cameras'
rendered views as tabs. A search: the room in 3D, the detection curve, the searchers' views as tabs.
"""
from __future__ import annotations

import rerun.blueprint as rrb


def negotiation_layout(agent_paths: list[str]) -> rrb.Blueprint:
    """``agent_paths``: each camera's entity (its view is logged under ``<path>/view``)."""
    side = rrb.Vertical(
        rrb.TimeSeriesView(name="Utility of each camera", origin="utility", contents=["+ $origin/**", "- $origin/global"]),
        rrb.TimeSeriesView(name="Coverage and global utility", origin="/", contents=["+ coverage/**", "+ utility/global"]),
        rrb.TextLogView(name="Messages", origin="messages"),
        row_shares=[2, 2, 3])
    return _layout(rrb.Spatial3DView(name="World", origin="world"), side, agent_paths)


def search_layout(searcher_paths: list[str]) -> rrb.Blueprint:
    side = rrb.Vertical(rrb.TimeSeriesView(name="Detection", origin="search"))
    return _layout(rrb.Spatial3DView(name="Room", origin="world"), side, searcher_paths)


def _layout(world: rrb.Spatial3DView, side: rrb.Vertical, camera_paths: list[str]) -> rrb.Blueprint:
    top = rrb.Horizontal(world, side, column_shares=[3, 1])
    if not camera_paths:
        return rrb.Blueprint(top, collapse_panels=True)
    views = rrb.Tabs(*[rrb.Spatial2DView(name=path.rsplit("/", 1)[-1], origin=path, contents=["+ $origin/view"])
                       for path in camera_paths])
    return rrb.Blueprint(rrb.Vertical(top, views, row_shares=[3, 1]), collapse_panels=True)
