"""Grasp angle from the minimum-area bounding box, thesis section 4.1.5 (Eq. 4.3-4.9, Fig. 4.7).

Angles are in image coordinates (x right = column, y down = row), ``atan2(dy, dx)``, radians,
wrapped to (-pi/2, pi/2]: a grasp direction is a line, so ``a`` and ``a + pi`` are the same grasp.
The grasp direction is the direction in which the two fingers close: along the short side of the
minimal box ("the smallest edge of its minimal bounding box").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vaplan._checks import reject
from vaplan.errors import require

__all__ = [
    "RotatedBox",
    "wrap_half_pi",
    "angle_difference",
    "convex_hull",
    "min_area_box",
    "contact_points",
    "box_from_contacts",
    "grasp_from_box",
    "grasp_angle",
    "mask_points",
]


def wrap_half_pi(a: float) -> float:
    """Wrap an angle (radians) of a line to (-pi/2, pi/2].

    Parameters
    ----------
    a : float
        A line angle in radians.

    Returns
    -------
    float
        The same line's angle in (-pi/2, pi/2].

    Examples
    --------
    >>> import math
    >>> from vaplan.vision.grasp import wrap_half_pi
    >>> round(wrap_half_pi(math.pi * 0.75), 6) == round(-math.pi / 4, 6)
    True
    """
    a = (float(a) + math.pi / 2) % math.pi - math.pi / 2
    return math.pi / 2 if a <= -math.pi / 2 + 1e-12 else a


def angle_difference(a: float, b: float) -> float:
    """Smallest absolute difference between two line angles (modulo pi).

    Parameters
    ----------
    a, b : float
        Line angles in radians.

    Returns
    -------
    float
        The difference in radians, in [0, pi/2].

    Examples
    --------
    >>> import math
    >>> from vaplan.vision.grasp import angle_difference
    >>> round(angle_difference(0.1, math.pi - 0.1), 6)
    0.2
    """
    d = abs(wrap_half_pi(a - b))
    return min(d, math.pi - d)


@dataclass(frozen=True)
class RotatedBox:
    """A rectangle: ``corners`` (4, 2) in order around it, ``center``, side lengths and angle.

    ``angle`` is the direction of the side from ``corners[0]`` to ``corners[1]`` (length ``w``);
    the side from ``corners[1]`` to ``corners[2]`` has length ``h``.
    """

    corners: np.ndarray
    center: tuple[float, float]
    w: float
    h: float
    angle: float

    @property
    def short_side_angle(self) -> float:
        """Direction of the shorter side, wrapped to (-pi/2, pi/2]."""
        a = self.angle if self.w <= self.h else self.angle + math.pi / 2
        return wrap_half_pi(a)


def mask_points(mask: np.ndarray) -> np.ndarray:
    """Pixel corner points of a boolean mask's boundary: ``(N, 2)`` float (x, y).

    Each pixel is a unit square centred on its integer coordinates, so a one-pixel mask has a
    1 x 1 box; the outer contour (OpenCV border following) is expanded to the pixel corners.
    """
    cv2 = require("cv2", "vision")
    m = np.ascontiguousarray(mask, dtype=np.uint8)
    if m.ndim != 2 or not m.any():
        reject(mask, "mask", "a non-empty H x W boolean image", source="mask",
               shown=f"shape {m.shape}" if m.ndim != 2 else f"an empty {m.shape[0]} x {m.shape[1]} image")
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    pts = np.concatenate([c.reshape(-1, 2) for c in contours]).astype(np.float64)
    off = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
    return (pts[:, None, :] + off[None]).reshape(-1, 2)


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Convex hull by Andrew's monotone chain, counter-clockwise in (x, y), no collinear points."""
    p = np.unique(np.asarray(points, np.float64), axis=0)
    if len(p) <= 2:
        return p

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list = []
    for q in p:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], q) <= 0:
            lower.pop()
        lower.append(q)
    upper: list = []
    for q in p[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], q) <= 0:
            upper.pop()
        upper.append(q)
    return np.array(lower[:-1] + upper[:-1])


def min_area_box(points: np.ndarray) -> RotatedBox:
    """Minimum-area enclosing rectangle by rotating calipers over the hull edges.

    One side of the minimal rectangle lies on a hull edge (Freeman & Shapira), so each edge
    direction is tried. This is our own implementation; tests cross-check it with
    ``cv2.minAreaRect``.
    """
    pts = np.asarray(points, np.float64)
    if len(pts) > 16:  # OpenCV's hull for speed; convex_hull() is the plain reference
        cv2 = require("cv2", "vision")
        idx = cv2.convexHull(pts.astype(np.float32), returnPoints=False).ravel()
        hull = pts[idx]
    else:
        hull = convex_hull(pts)
    if len(hull) == 1:
        c = hull[0]
        return RotatedBox(np.repeat(c[None], 4, 0), (float(c[0]), float(c[1])), 0.0, 0.0, 0.0)
    edges = np.roll(hull, -1, axis=0) - hull
    ang = np.unique(np.mod(np.arctan2(edges[:, 1], edges[:, 0]), np.pi / 2))
    # every candidate direction at once: projections (N, K) on u = (cos a, sin a), v = u rotated
    cu, su = np.cos(ang), np.sin(ang)
    pu = hull[:, :1] * cu + hull[:, 1:] * su
    pv = -hull[:, :1] * su + hull[:, 1:] * cu
    area = (pu.max(axis=0) - pu.min(axis=0)) * (pv.max(axis=0) - pv.min(axis=0))
    k = int(np.flatnonzero(area <= area.min() + 1e-9)[0])  # the first of the (near-)tying minima
    a = float(ang[k])
    u = np.array([cu[k], su[k]])
    v = np.array([-u[1], u[0]])
    u0, u1, v0, v1 = pu[:, k].min(), pu[:, k].max(), pv[:, k].min(), pv[:, k].max()
    corners = np.array([u0 * u + v0 * v, u1 * u + v0 * v, u1 * u + v1 * v, u0 * u + v1 * v])
    c = corners.mean(axis=0)
    return RotatedBox(corners, (float(c[0]), float(c[1])), float(u1 - u0), float(v1 - v0), float(a))


def contact_points(corners: np.ndarray) -> dict[str, tuple[float, float]]:
    """The four points where a rotated box touches its axis-aligned box (Fig. 4.7).

    Returns ``left`` (x = P1), ``bottom`` (y = q4, image y down), ``right`` (x = P3) and ``top``
    (y = q1). Ties (an axis-aligned box touches along whole sides) are broken so that the points
    run left -> bottom -> right -> top around the box: left takes the lowest, bottom the
    rightmost, right the highest and top the leftmost candidate.
    """
    c = np.asarray(corners, np.float64)
    tol = 1e-9 * max(1.0, float(np.abs(c).max()))
    x, y = c[:, 0], c[:, 1]
    ctr = c.mean(axis=0)
    # walk the corners left -> bottom -> right -> top: decreasing atan2(y - cy, x - cx), y down
    order = np.argsort(-np.arctan2(y - ctr[1], x - ctr[0]), kind="stable")
    cand = np.nonzero(x <= x.min() + tol)[0]
    first = cand[np.argmax(y[cand])]
    k = int(np.nonzero(order == first)[0][0])
    seq = [c[order[(k + j) % 4]] for j in range(4)]
    return {n: (float(p[0]), float(p[1])) for n, p in zip(("left", "bottom", "right", "top"), seq, strict=True)}


def box_from_contacts(corners: np.ndarray) -> tuple[float, float, float]:
    """Eq. 4.3-4.9: side lengths and rotation of the minimal box from its contact points.

    With ``P1, P3`` the x bounds and ``q1, q4`` the y bounds of the axis-aligned box, and the
    contact points left ``(P1, y2)``, bottom ``(x1, q4)`` and right ``(P3, y4)``:

    - Eq. 4.3: ``w = sqrt((x1 - P1)^2 + (q4 - y2)^2)`` (left -> bottom side),
    - Eq. 4.4: ``h = sqrt((P3 - x1)^2 + (q4 - y4)^2)`` (bottom -> right side; the thesis' printed
      ``x3 - P1`` is read as the horizontal run of that side),
    - Eq. 4.5-4.6: ``A_bb = (P3 - P1)(q4 - q1)``, ``A_ob = w h``,
    - Eq. 4.9: ``theta = 1/2 asin(2 (A_bb - A_ob) / (h^2 + w^2))`` in [0, pi/4].

    Returns
    -------
    (w, h, theta)
    """
    c = np.asarray(corners, np.float64)
    p1, p3 = c[:, 0].min(), c[:, 0].max()
    q1, q4 = c[:, 1].min(), c[:, 1].max()
    cp = contact_points(c)
    x1, _ = cp["bottom"]
    _, y2 = cp["left"]
    _, y4 = cp["right"]
    w = math.hypot(x1 - p1, q4 - y2)  # Eq. 4.3
    h = math.hypot(p3 - x1, q4 - y4)  # Eq. 4.4
    a_bb = (p3 - p1) * (q4 - q1)  # Eq. 4.5
    a_ob = w * h  # Eq. 4.6
    denom = h * h + w * w
    s = 0.0 if denom == 0 else min(1.0, max(0.0, 2.0 * (a_bb - a_ob) / denom))
    theta = 0.5 * math.asin(s)  # Eq. 4.9
    return w, h, theta


#: :func:`box_from_contacts` under its equation number (Eq. 4.9), for callers written against it.
eq49_angle = box_from_contacts


def grasp_from_box(corners: np.ndarray) -> float:
    """Grasp angle (along the short side) of a rotated box via Eq. 4.3-4.9.

    Eq. 4.9 gives only the magnitude ``theta`` in [0, pi/4] of the rotation between the boxes
    (``sin 2 theta`` cannot tell ``theta`` from ``pi/2 - theta``). The contact points resolve it: the
    left -> bottom side (length ``w``) descends at ``alpha = theta`` when its horizontal run is
    longer than its vertical drop, else ``alpha = pi/2 - theta``; the other side points at
    ``alpha - pi/2``. The short side's direction is the grasp.
    """
    c = np.asarray(corners, np.float64)
    w, h, theta = box_from_contacts(c)
    cp = contact_points(c)
    p1 = c[:, 0].min()
    q4 = c[:, 1].max()
    run = cp["bottom"][0] - p1
    drop = q4 - cp["left"][1]
    alpha = theta if run >= drop else math.pi / 2 - theta  # direction of the w side (y down)
    return wrap_half_pi(alpha if w <= h else alpha - math.pi / 2)


def grasp_angle(mask: np.ndarray) -> float:
    """Grasp angle of a region mask: minimal box of its boundary, then Eq. 4.3-4.9.

    Parameters
    ----------
    mask : numpy.ndarray
        A boolean region mask.

    Returns
    -------
    float
        The grasp angle in radians, in (-pi/2, pi/2] (along the box's short side).
    """
    return grasp_from_box(min_area_box(mask_points(mask)).corners)
