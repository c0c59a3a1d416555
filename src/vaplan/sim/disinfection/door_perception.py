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
           "hud_distances", "hud_window_pixels", "HUD_WINDOWS", "camera_points", "regions_bounds"]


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
                      min_area: int = 12, limit: int | None = None, bridge: np.ndarray | None = None,
                      split: float = 0.0) -> list[HandleDetection]:
    """Every region standing ``proud`` (m) in front of the door plane and not cut by the
    picture's side or top edge, of at least ``min_area`` pixels, largest first (the first
    ``limit`` of them).

    ``bridge`` (optional, a mask of the picture): pixels without depth that may belong to a region
    (a clipped highlight on a metal grip): the morphology and the labelling count them as the
    region's, so the thin strips of depth beside a highlight survive the opening and the two sides
    of a highlight are one region; the region's points are still only its pixels with depth.
    ``split`` > 0: a region keeps only the pixels standing at least that fraction of its 90th
    percentile proud of the door (a grip 5-10 cm proud parts from a lock or a plate 1-3 cm proud
    that touches it in the picture), and the pixel count is of those."""
    from scipy import ndimage

    plane = plane or door_plane(depth, focal)
    if plane is None:
        return []
    h, w = depth.shape
    ok = _valid(depth)
    z = np.where(ok, depth, np.nan).astype(np.float64)
    cx, cy = (w - 1) / 2, (h - 1) / 2
    gx, gy = _pixel_rays(h, w, focal)
    X = gx * z
    Y = gy * z
    with np.errstate(invalid="ignore"):
        front = (plane.a * X + plane.b * Y + plane.c) - z
        mask = ok & (front > proud[0]) & (front < proud[1])
    depth_mask = None
    if bridge is not None:
        depth_mask = mask.copy()
        mask |= bridge & ~ok
    top = int(h * 0.8)
    mask[top:, :] = False  # the arm and the floor in the bottom of the frame
    m = mask[:top + 3]  # the morphology on the rows that can hold a region (three rows of margin)
    opened = _dilate(_erode(m))  # scipy.ndimage.binary_opening with its cross, on shifts
    mask[:top + 3] = opened | (m & _dilate(_dilate(opened)))
    lab, n = ndimage.label(mask)
    if depth_mask is not None:  # a region's pixels are those with depth; bridged ones only join them
        depth_mask[top:, :] = False
        lab[~depth_mask] = 0
        mask &= depth_mask
    if n == 0:
        return []
    # every labelled pixel once, grouped by region (row-major within each): the regions' pixels
    # without a pass over the picture per region
    flat = lab.ravel()
    pix = np.flatnonzero(flat)
    labs = flat[pix]
    order = np.argsort(labs, kind="stable")
    pix, labs = pix[order], labs[order]
    cut = np.searchsorted(labs, np.arange(1, n + 2))
    sizes = np.diff(cut).astype(np.float64)
    # a handle is compact and inside the picture: a region cut by the frame's side or top edge
    # is a wall, a door frame, a closer
    edge = np.unique(np.concatenate([lab[0, :], lab[:, 0], lab[:, -1]]))
    sizes[edge[edge > 0] - 1] = 0
    rows_all, cols_all = np.divmod(pix, w)
    z_all = z.ravel()[pix]
    ranked = np.argsort(-sizes, kind="stable")
    ranked = ranked[sizes[ranked] >= min_area]
    if split <= 0:
        if limit is not None:
            ranked = ranked[:limit]
        # every region's pixels are a slice of the grouped arrays: sums, extremes and points at once
        P_all = np.stack([(cols_all - cx) / focal * z_all, (cy - rows_all) / focal * z_all, z_all], axis=1)
        counts = np.diff(cut)
        filled = np.flatnonzero(counts > 0)  # reduceat over the non-empty regions' slices
        at = np.full(n, -1)
        at[filled] = np.arange(len(filled))
        heads = cut[filled]
        sum_c, sum_r = np.add.reduceat(cols_all, heads), np.add.reduceat(rows_all, heads)
        min_c, min_r = np.minimum.reduceat(cols_all, heads), np.minimum.reduceat(rows_all, heads)
        max_c, max_r = np.maximum.reduceat(cols_all, heads), np.maximum.reduceat(rows_all, heads)
        out = []
        for k in ranked:
            j, n_k = at[k], int(counts[k])
            out.append(HandleDetection((float(sum_c[j]) / n_k, float(sum_r[j]) / n_k),
                                       (int(min_c[j]), int(min_r[j]), int(max_c[j]), int(max_r[j])), n_k,
                                       P_all[cut[k]:cut[k + 1]]))
        return out
    out = []
    for k in ranked:
        if limit is not None and len(out) >= limit:
            break
        rr, cc, zz = rows_all[cut[k]:cut[k + 1]], cols_all[cut[k]:cut[k + 1]], z_all[cut[k]:cut[k + 1]]
        fr = front.ravel()[pix[cut[k]:cut[k + 1]]]
        keep = fr >= split * float(np.percentile(fr, 90))
        rr, cc, zz = rr[keep], cc[keep], zz[keep]
        if rr.size < min_area:
            continue
        pts = np.stack([(cc - cx) / focal * zz, (cy - rr) / focal * zz, zz], axis=1)
        out.append(HandleDetection((float(cc.mean()), float(rr.mean())),
                                   (int(cc.min()), int(rr.min()), int(cc.max()), int(rr.max())), int(rr.size), pts))
    return out


_RAYS: dict[tuple[int, int, float], tuple[np.ndarray, np.ndarray]] = {}


def _pixel_rays(h: int, w: int, focal: float) -> tuple[np.ndarray, np.ndarray]:
    """The pixels' ``(col - cx) / focal`` and ``(cy - row) / focal`` (a camera's static grids,
    kept per resolution and focal length)."""
    key = (h, w, float(focal))
    got = _RAYS.get(key)
    if got is None:
        rows, cols = np.mgrid[0:h, 0:w]
        cx, cy = (w - 1) / 2, (h - 1) / 2
        got = (cols - cx) / focal, (cy - rows) / focal
        for a in got:
            a.setflags(write=False)
        if len(_RAYS) > 8:
            _RAYS.clear()
        _RAYS[key] = got
    return got


def _erode(m: np.ndarray) -> np.ndarray:
    """Binary erosion by the 3 x 3 cross, outside the picture False (``scipy.ndimage.binary_erosion``'s
    default structure and border)."""
    out = m.copy()
    out[1:, :] &= m[:-1, :]
    out[:-1, :] &= m[1:, :]
    out[:, 1:] &= m[:, :-1]
    out[:, :-1] &= m[:, 1:]
    out[0, :] = out[-1, :] = False
    out[:, 0] = out[:, -1] = False
    return out


def _dilate(m: np.ndarray) -> np.ndarray:
    """Binary dilation by the 3 x 3 cross (``scipy.ndimage.binary_dilation``'s default)."""
    out = m.copy()
    out[1:, :] |= m[:-1, :]
    out[:-1, :] |= m[1:, :]
    out[:, 1:] |= m[:, :-1]
    out[:, :-1] |= m[:, 1:]
    return out


def regions_bounds(dets: list[HandleDetection]) -> tuple[np.ndarray, np.ndarray]:
    """:func:`handle_bounds` of every region at once: centres and half extents, ``(n, 3)`` each,
    the same numbers (numpy's linear percentile, computed over the regions' sorted points)."""
    if not dets:
        return np.zeros((0, 3)), np.zeros((0, 3))
    counts = np.array([len(d.points) for d in dets])
    P = np.concatenate([d.points for d in dets])
    lab = np.repeat(np.arange(len(dets)), counts)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    out = []
    for q in (np.true_divide(5, 100), np.true_divide(95, 100)):
        v = (counts - 1) * q
        prev = np.floor(v)
        above = v >= counts - 1
        gamma = v - prev
        prev_i = np.where(above, counts - 1, prev).astype(np.intp)
        next_i = np.where(above, counts - 1, prev + 1).astype(np.intp)
        cols = []
        for axis in range(3):
            vals = P[np.lexsort((P[:, axis], lab)), axis]
            a, b = vals[start + prev_i], vals[start + next_i]
            diff = b - a
            r = a + diff * gamma
            hi = gamma >= 0.5
            r[hi] = (b - diff * (1 - gamma))[hi]
            cols.append(r)
        out.append(np.stack(cols, axis=1))
    lo, hi = out
    return (lo + hi) / 2, np.maximum((hi - lo) / 2, 0.008)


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
