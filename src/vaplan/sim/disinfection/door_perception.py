"""What the robot sees of the door and the handle in an RGB-D frame (P1, P2, P3, P4, P5).

All functions are pure over a :class:`~vaplan.sim.disinfection.door_world.DoorFrame` (plus the camera
intrinsics) and never read the simulator's state. Invalid depth (0, NaN, +/-inf, negative) is
masked, never filled.

- :func:`door_plane`: robust fit of the door/wall plane ``Z = a X + b Y + c`` in camera
  coordinates (x right, y up, z forward) by iteratively trimmed least squares; returns the
  perpendicular distance and the yaw of the plane relative to the image plane (the alignment
  error of P2).
- :func:`find_handle`: pixels standing 1.5-15 cm proud of the door plane, largest connected
  region not cut by the picture's side or top edge (P1 target identification, P4), and
  :func:`handle_candidates` every such region (P3's tracker chooses among them).
- :func:`handle_bounds`: the region's 3D extent (P4 kinematic bounds) and
  :func:`classify_handle` the coverage model by aspect ratio (P5).
- :func:`hud_distances`: the left / centre / right distance readouts of the operator's HUD
  (Fig. 4.16).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Plane", "HandleDetection", "door_plane", "find_handle", "handle_candidates", "handle_bounds", "classify_handle",
           "hud_distances", "hud_window_pixels", "HUD_WINDOWS", "camera_points"]


@dataclass(frozen=True)
class Plane:
    """``Z = a X + b Y + c`` in camera coordinates; ``distance`` (m) from the camera centre,
    ``yaw`` (rad): positive when the plane's right side (image right) is farther away."""

    a: float
    b: float
    c: float
    distance: float
    yaw: float
    inliers: int


@dataclass(frozen=True)
class HandleDetection:
    """The handle region: image centroid ``(col, row)``, bounding box ``(c0, r0, c1, r1)``, pixel
    count, and the region's camera-frame points (n, 3)."""

    centroid: tuple[float, float]
    box: tuple[int, int, int, int]
    area: int
    points: np.ndarray


def _valid(depth: np.ndarray) -> np.ndarray:
    z = np.asarray(depth, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        return np.isfinite(z) & (z > 0.05)


def camera_points(depth: np.ndarray, focal: float, mask: np.ndarray | None = None) -> np.ndarray:
    """Camera-frame points (x right, y up, z forward) of the valid pixels (within ``mask``)."""
    h, w = depth.shape
    ok = _valid(depth) if mask is None else (_valid(depth) & mask)
    rows, cols = np.nonzero(ok)
    z = depth[rows, cols].astype(np.float64)
    cx, cy = (w - 1) / 2, (h - 1) / 2
    return np.stack([(cols - cx) / focal * z, (cy - rows) / focal * z, z], axis=1)


def door_plane(depth: np.ndarray, focal: float, *, iterations: int = 4, keep: float = 0.7,
               stride: int = 4) -> Plane | None:
    """Robust plane through the far surface (door and wall) of the frame; None if too little
    valid depth. The floor (lower third of the image) is left out."""
    h, w = depth.shape
    sub = np.zeros(depth.shape, bool)
    sub[: int(h * 0.62):stride, ::stride] = True
    P = camera_points(depth, focal, sub)
    if len(P) < 30:
        return None
    # the door is the farthest large surface: start from the far half of the points
    far = P[P[:, 2] >= np.median(P[:, 2])]
    X = far
    coef = None
    for _ in range(iterations):
        A = np.column_stack([X[:, 0], X[:, 1], np.ones(len(X))])
        coef, *_ = np.linalg.lstsq(A, X[:, 2], rcond=None)
        r = np.abs(P[:, 2] - (coef[0] * P[:, 0] + coef[1] * P[:, 1] + coef[2]))
        thr = max(np.quantile(r, keep), 0.01)
        X = P[r <= thr]
        if len(X) < 30:
            return None
    a, b, c = (float(v) for v in coef)
    n = math.sqrt(1 + a * a + b * b)
    return Plane(a, b, c, c / n, math.atan(a), len(X))


def find_handle(depth: np.ndarray, focal: float, plane: Plane | None = None, *, proud=(0.015, 0.15),
                min_area: int = 12) -> HandleDetection | None:
    """The largest region standing ``proud`` (m) in front of the door plane, or None."""
    found = handle_candidates(depth, focal, plane, proud=proud, min_area=min_area, limit=1)
    return found[0] if found else None


def handle_candidates(depth: np.ndarray, focal: float, plane: Plane | None = None, *, proud=(0.015, 0.15),
                      min_area: int = 12, limit: int | None = None) -> list[HandleDetection]:
    """Every region standing ``proud`` (m) in front of the door plane and not cut by the
    picture's side or top edge, of at least ``min_area`` pixels, largest first (the first
    ``limit`` of them)."""
    from scipy import ndimage

    plane = plane or door_plane(depth, focal)
    if plane is None:
        return []
    h, w = depth.shape
    ok = _valid(depth)
    rows, cols = np.mgrid[0:h, 0:w]
    z = np.where(ok, depth, np.nan).astype(np.float64)
    cx, cy = (w - 1) / 2, (h - 1) / 2
    X = (cols - cx) / focal * z
    Y = (cy - rows) / focal * z
    with np.errstate(invalid="ignore"):
        front = (plane.a * X + plane.b * Y + plane.c) - z
        mask = ok & (front > proud[0]) & (front < proud[1])
    top = int(h * 0.8)
    mask[top:, :] = False  # the arm and the floor in the bottom of the frame
    m = mask[:top + 3]  # the morphology on the rows that can hold a region (three rows of margin)
    opened = ndimage.binary_opening(m, iterations=1)
    mask[:top + 3] = opened | (m & ndimage.binary_dilation(opened, iterations=2))
    lab, n = ndimage.label(mask)
    if n == 0:
        return []
    sizes = ndimage.sum(mask, lab, index=np.arange(1, n + 1))
    # a handle is compact and inside the picture: a region cut by the frame's side or top edge
    # is a wall, a door frame, a closer
    edge = np.unique(np.concatenate([lab[0, :], lab[:, 0], lab[:, -1]]))
    sizes[edge[edge > 0] - 1] = 0
    out = []
    slices = ndimage.find_objects(lab)
    for k in np.argsort(-sizes, kind="stable"):
        if sizes[k] < min_area or (limit is not None and len(out) >= limit):
            break
        sl = slices[k]
        sub = lab[sl] == k + 1
        rr, cc = np.nonzero(sub)
        rr, cc = rr + sl[0].start, cc + sl[1].start
        zz = z[rr, cc]
        pts = np.stack([(cc - cx) / focal * zz, (cy - rr) / focal * zz, zz], axis=1)
        out.append(HandleDetection((float(cc.mean()), float(rr.mean())),
                                   (int(cc.min()), int(rr.min()), int(cc.max()), int(rr.max())), int(sub.sum()), pts))
    return out


def handle_bounds(det: HandleDetection) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame centre and half extents (x right, y up, z forward) of the handle region
    (5th-95th percentiles, so a few stray pixels do not stretch it)."""
    P = det.points
    lo = np.percentile(P, 5, axis=0)
    hi = np.percentile(P, 95, axis=0)
    centre = (lo + hi) / 2
    half = np.maximum((hi - lo) / 2, 0.008)
    return centre, half


def classify_handle(half_width: float, half_height: float, *, ratio: float = 1.6) -> str:
    """The coverage model for a grip of these half sizes: ``lever`` (wide), ``bar`` (tall) or
    ``knob``."""
    if half_width > ratio * half_height:
        return "lever"
    if half_height > ratio * half_width:
        return "bar"
    return "knob"


#: The HUD's distance readout windows (Fig. 4.16): rows and columns as fractions of the frame,
#: left, centre, right in the frame's middle band.
HUD_WINDOWS = tuple(((0.30, 0.45), (c0, c0 + 0.10)) for c0 in (0.08, 0.45, 0.82))


def hud_window_pixels(height: int, width: int, *, stride: int = 1):
    """The ``(cols, rows)`` pixel grids of the three :data:`HUD_WINDOWS` (every ``stride``-th)."""
    out = []
    for (r0, r1), (c0, c1) in HUD_WINDOWS:
        rr, cc = np.mgrid[int(height * r0):int(height * r1):stride, int(width * c0):int(width * c1):stride]
        out.append((cc.ravel(), rr.ravel()))
    return out


def hud_distances(depth: np.ndarray) -> tuple[float, float, float]:
    """Left, centre and right distance readouts (m): the median valid depth in the three
    :data:`HUD_WINDOWS` of the frame; NaN where a window has no valid depth."""
    h, w = depth.shape
    out = []
    for (r0, r1), (c0, c1) in HUD_WINDOWS:
        win = depth[int(h * r0):int(h * r1), int(w * c0):int(w * c1)]
        out.append(_median_valid(win))
    return out[0], out[1], out[2]


def _median_valid(z: np.ndarray) -> float:
    ok = _valid(z)
    return float(np.median(z[ok])) if ok.any() else math.nan
