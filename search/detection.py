"""The detection function b(c, f) (seed section 4) and the angle sizes that cover the depth (section 6.1).

Reference detection function, for the reference angle size <w0, h0> and its effective range
[near0, far0] (our choice; the seed measures it by experiment)::

    b0(theta0, delta0, l0) = (1 - u^8) (1 - v^8) (1 - s^8)
    u = tan(theta0) / tan(w0 / 2),  v = tan(delta0) / tan(h0 / 2),  s = (2 l0 - near0 - far0) / (far0 - near0)

It is 1 at the image centre in mid-range and falls smoothly to 0 at the image border and at near0
and far0, staying above 0.9 over most of the view (|u| < 0.75): a recogniser works until the target
nears the frame or the ends of its range; b = peak * b0. Another angle size <w, h> is carried to the reference by eqs 13, 18, 19.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scene.search_spec import Detection


@dataclass(frozen=True)
class AngleSize:
    """One zoom setting: full angles (radians) and its effective range along the axis (eqs 26-28)."""

    w: float
    h: float
    near: float
    far: float


def angle_sizes(detection: Detection, depth: float) -> list[AngleSize]:
    """Eqs 26-28: <w_i, h_i> and [N_i, F_i] for i = 0.. while N_i < ``depth`` (or ``zoom_levels`` of them)."""
    w0, h0 = math.radians(detection.w0_deg), math.radians(detection.h0_deg)
    near0, far0 = detection.near0, detection.far0
    ratio = near0 / far0
    sizes = [AngleSize(w0, h0, near0, far0)]
    limit = detection.zoom_levels or 64
    while len(sizes) < limit:
        i = len(sizes)
        near = far0 * (far0 / near0) ** (i - 1)
        if detection.zoom_levels is None and near >= depth:
            break
        sizes.append(AngleSize(2 * math.atan(ratio ** i * math.tan(w0 / 2)), 2 * math.atan(ratio ** i * math.tan(h0 / 2)),
                               near, far0 * (far0 / near0) ** i))
    return sizes


def angle_sizes_at(detection: Detection, low, high, position) -> list[AngleSize]:
    """The angle sizes a camera at ``position`` needs: the depth is its distance to the region's farthest corner."""
    corners = np.array(np.meshgrid(*zip(low, high))).reshape(3, -1).T
    return angle_sizes(detection, float(np.max(np.linalg.norm(corners - np.asarray(position, float), axis=1))))


def to_reference(theta: np.ndarray, delta: np.ndarray, l: np.ndarray, size: AngleSize,
                 detection: Detection) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eqs 18, 19 and 13: (theta0, delta0, l0) that look, at the reference angle size, as (theta, delta, l) at ``size``."""
    tw0, th0 = math.tan(math.radians(detection.w0_deg) / 2), math.tan(math.radians(detection.h0_deg) / 2)
    tw, th = math.tan(size.w / 2), math.tan(size.h / 2)
    theta0 = np.arctan(np.tan(theta) * tw0 / tw)
    delta0 = np.arctan(np.tan(delta) * th0 / th)
    l0 = l * math.sqrt(tw * th / (tw0 * th0))
    return theta0, delta0, l0


def reference_b0(theta0: np.ndarray, delta0: np.ndarray, l0: np.ndarray, detection: Detection) -> np.ndarray:
    """b0 at the reference angle size (module docstring); 0 outside the image or the effective range."""
    u = np.tan(theta0) / math.tan(math.radians(detection.w0_deg) / 2)
    v = np.tan(delta0) / math.tan(math.radians(detection.h0_deg) / 2)
    s = (2 * l0 - detection.near0 - detection.far0) / (detection.far0 - detection.near0)
    value = (1 - u ** 8) * (1 - v ** 8) * (1 - s ** 8)
    inside = (np.abs(u) < 1) & (np.abs(v) < 1) & (np.abs(s) < 1)
    return np.where(inside, value, 0.0)


def camera_axes(pan: float, tilt: float) -> np.ndarray:
    """(3, 3) float: rows are the image x (width) axis, image y (height) axis and viewing axis in world
    coordinates; tilt is measured from +z (up), pan counter-clockwise from +x (seed figure 2)."""
    axis = np.array([math.sin(tilt) * math.cos(pan), math.sin(tilt) * math.sin(pan), math.cos(tilt)])
    x = np.array([-math.sin(pan), math.cos(pan), 0.0])
    return np.stack([x, np.cross(axis, x), axis])


def detection_values(offsets: np.ndarray, pan: float, tilt: float, size: AngleSize,
                     detection: Detection) -> np.ndarray:
    """(k,) float: b for points at ``offsets`` (k, 3) from the camera centre, ignoring occlusion.

    Eqs 18 and 19 followed by b0's normalisation reduce to u = tan(theta) / tan(w / 2) (and v alike), so
    the fast form skips the arctan/tan round trip; tests check it against :func:`reference_b0` of
    :func:`to_reference`.
    """
    x, y, z = camera_axes(pan, tilt) @ offsets.T
    ahead = z > 1e-12
    zs = np.where(ahead, z, 1.0)
    tw0, th0 = math.tan(math.radians(detection.w0_deg) / 2), math.tan(math.radians(detection.h0_deg) / 2)
    tw, th = math.tan(size.w / 2), math.tan(size.h / 2)
    u, v = x / (zs * tw), y / (zs * th)
    l0 = zs * math.sqrt(tw * th / (tw0 * th0))  # eq 13
    s = (2 * l0 - detection.near0 - detection.far0) / (detection.far0 - detection.near0)
    u2, v2, s2 = u * u, v * v, s * s
    u4, v4, s4 = u2 * u2, v2 * v2, s2 * s2
    value = (1 - u4 * u4) * (1 - v4 * v4) * (1 - s4 * s4)
    inside = ahead & (u2 < 1) & (v2 < 1) & (s2 < 1)
    return np.where(inside, detection.peak * value, 0.0)
