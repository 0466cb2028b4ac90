"""A still picture of a finished negotiation: an overview of the scene with the target facets coloured
by the camera that inspects them, beside each final camera's own ray-cast view. Made without a GUI."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from scene.camera_frame import world_from_camera
from scene.output import atomic_write
from scene.render import PinholeView, SceneRenderer, colour_image
from viewer import palette
from viewer.negotiation import VIEW_SIZE, NegotiationLog

MAX_COLUMNS = 6
OVERVIEW_DIRECTION = np.array([0.5, -0.9, 1.6])  # high, so that cameras around the scene spread out
OVERVIEW_FOV = np.radians(50.0)


def overview(log: NegotiationLog) -> Image.Image:
    """The scene from above and to the side, cameras marked by coloured discs, 2 x 2 tiles large."""
    scene = log.problem.scene
    cameras = np.array([placement.position for placement in log.intentions.values()]).reshape(-1, 3)
    view = _framing(np.vstack([_corners(scene.bounds), cameras]), 2 * VIEW_SIZE[0], 2 * VIEW_SIZE[1])
    picture = Image.fromarray(colour_image(SceneRenderer(scene).render(view), log.coverage_colours()))
    draw = ImageDraw.Draw(picture)
    for camera_id, placement in log.intentions.items():
        x, y = view.project(np.asarray([placement.position]))[0]
        if np.isfinite(x):
            colour = palette.cycle(log.camera_index[camera_id])
            draw.ellipse([x - 6, y - 6, x + 6, y + 6], fill=colour, outline=(255, 255, 255))
            draw.text((x + 8, y - 6), camera_id, fill=(255, 255, 255))
    return picture


def _corners(bounds: np.ndarray) -> np.ndarray:
    """(8, 3) corners of a (2, 3) box."""
    return np.array([[bounds[i, 0], bounds[j, 1], bounds[k, 2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])


def _framing(points: np.ndarray, width: int, height: int, margin: float = 0.9) -> PinholeView:
    """The overview camera along OVERVIEW_DIRECTION, as near as it can be with every point in the image."""
    centre = (points.min(axis=0) + points.max(axis=0)) / 2.0
    direction = OVERVIEW_DIRECTION / np.linalg.norm(OVERVIEW_DIRECTION)
    probe = PinholeView(centre + direction, centre, OVERVIEW_FOV, width, height)
    offsets = (points - centre) @ world_from_camera(probe.position, centre)  # (n, 3): right, down, forward
    tan_y = margin * np.tan(0.5 * OVERVIEW_FOV)
    tan_x = tan_y * width / height
    distance = np.max(np.maximum(np.abs(offsets[:, 0]) / tan_x, np.abs(offsets[:, 1]) / tan_y) - offsets[:, 2])
    return PinholeView(centre + max(distance, 1e-3) * direction, centre, OVERVIEW_FOV, width, height)


def compose(log: NegotiationLog) -> Image.Image:
    """Overview in the top-left 2 x 2 tiles, then one tile per final camera view, captioned."""
    width, height = VIEW_SIZE
    columns = min(MAX_COLUMNS, 2 + -(-len(log.final_views) // 2))
    rows = max(2, -(-(4 + len(log.final_views)) // columns))
    canvas = Image.new("RGB", (columns * width, rows * height), (16, 16, 20))
    canvas.paste(overview(log), (0, 0))
    free = [(col, row) for row in range(rows) for col in range(columns) if not (row < 2 and col < 2)]
    draw = ImageDraw.Draw(canvas)
    for (col, row), (camera_id, image) in zip(free, log.final_views.items()):
        canvas.paste(Image.fromarray(image), (col * width, row * height))
        draw.rectangle([col * width, row * height, col * width + 12, row * height + 12],
                       fill=palette.cycle(log.camera_index[camera_id]))
        draw.text((col * width + 16, row * height + 1), f"{camera_id} -> {log.intentions[camera_id].target}",
                  fill=(255, 255, 255))
    return canvas


def write_png(log: NegotiationLog, path: str | Path) -> None:
    with atomic_write(path, "wb") as stream:
        compose(log).save(stream, format="PNG")
