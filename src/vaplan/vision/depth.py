"""Depth segmentation (Alg. 4.5) and distance to the imaging plane (section 4.1.1)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vaplan.errors import InputError, require
from vaplan.vision.plane import DEFAULT_FOVY_DEG, PlaneFit, fit_plane

__all__ = ["DepthSegmentation", "PlaneDistance", "check_depth", "fill_depth", "depth_segmentation",
           "plane_distance"]


def check_depth(depth: np.ndarray, *, source: str = "depth") -> np.ndarray:
    """Check an ``H x W`` depth image and return it as float32 (non-finite / <= 0 = no reading)."""
    d = np.asarray(depth)
    if d.ndim != 2:
        raise InputError(f"expected an H x W depth image, got shape {d.shape}", source=source)
    if not np.issubdtype(d.dtype, np.number):
        raise InputError(f"expected a numeric depth image, got dtype {d.dtype}", source=source)
    return d.astype(np.float32, copy=False)


def _valid(d: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        return np.isfinite(d) & (d > 0)


class PlaneDistance(float):
    """The camera's distance to the work surface (a float, depth units) that also reports the tilt.

    Attributes
    ----------
    tilt : radians between the optical axis and the surface normal (``nan`` for the histogram).
    normal_distance : perpendicular distance (depth units).
    method : ``"ransac"`` or ``"histogram"``.
    fit : the :class:`~vaplan.vision.plane.PlaneFit` (``None`` for the histogram).
    """

    tilt: float
    normal_distance: float
    method: str
    fit: PlaneFit | None

    def __new__(cls, value: float, *, tilt: float = math.nan, normal_distance: float = math.nan,
                method: str = "histogram", fit: PlaneFit | None = None):
        obj = super().__new__(cls, value)
        obj.tilt = tilt
        obj.normal_distance = normal_distance if not math.isnan(normal_distance) else float(value)
        obj.method = method
        obj.fit = fit
        return obj

    def __repr__(self) -> str:
        tilt = "nan" if math.isnan(self.tilt) else f"{math.degrees(self.tilt):.2f} deg"
        return f"PlaneDistance({float(self)!r}, tilt={tilt}, method={self.method!r})"


def plane_distance(
    depth: np.ndarray,
    *,
    method: str = "ransac",
    bin_width: float | None = None,
    min_fraction: float = 0.5,
    focal: float | None = None,
    fovy_deg: float = DEFAULT_FOVY_DEG,
) -> PlaneDistance:
    """Camera distance to the work surface along the optical axis (section 4.1.1).

    Parameters
    ----------
    depth : numpy.ndarray
        The (H, W) depth image; invalid readings (0, negative, NaN, +/-inf) anywhere.
    method : {"ransac", "histogram"}
        ``"ransac"`` (default): the robust plane fit of :func:`vaplan.vision.plane.fit_plane`; the
        distance at the image centre, right for a tilted camera, which it reports (``.tilt``).
        ``"histogram"``: the thesis' rule -- the valid depths binned at ``bin_width`` (0.5 cm,
        "the effective statistical sensitivity of the depth measurement"); of the histogram's
        peaks (local maxima holding at least ``min_fraction`` of the largest bin's count, ours, so
        that single noisy bins do not count) the one at the least distance is the imaging plane;
        the value is the mean of the readings in that bin and its two neighbours. A tilted camera
        spreads the surface over several bins, and the nearest peak then lies short of the centre.
    bin_width : float, optional
        Histogram bins in depth units; by default 0.005 for float depth (metres) and 5 for
        integer depth (millimetres, as RGB-D cameras' raw 16-bit streams).
    min_fraction : float, default 0.5
        A histogram peak's least count, as a fraction of the largest bin's.
    focal : float, optional
        The camera's focal length (pixels), for the tilt.
    fovy_deg : float, default 58.0
        The camera's vertical field of view (degrees), when ``focal`` is not given.

    Returns
    -------
    PlaneDistance
        A float (depth units) carrying ``tilt``, ``normal_distance``, ``method`` and ``fit``.

    Raises
    ------
    InputError
        If the image has no valid reading or ``method`` is unknown.

    Examples
    --------
    >>> import numpy as np
    >>> d = np.full((60, 80), 0.5, np.float32); d[:5] = 0.0; d[20:30, 20:40] = 0.47
    >>> round(float(plane_distance(d)), 4), round(float(plane_distance(d, method="histogram")), 4)
    (0.5, 0.5)
    """
    if method == "ransac":
        fit = fit_plane(depth, focal=focal, fovy_deg=fovy_deg)
        return PlaneDistance(fit.distance, tilt=fit.tilt, normal_distance=fit.normal_distance,
                             method="ransac", fit=fit)
    if method != "histogram":
        raise InputError(f"unknown plane_distance method {method!r}; choose from 'ransac', 'histogram'",
                         place="method")
    raw = np.asarray(depth)
    if bin_width is None:
        bin_width = 5.0 if np.issubdtype(raw.dtype, np.integer) else 0.005
    d = check_depth(raw).astype(np.float64)
    v = d[_valid(d)]
    if v.size == 0:
        raise InputError("no valid depth reading (all non-finite or <= 0)", source="depth")
    lo = float(v.min())
    idx = np.floor((v - lo) / bin_width).astype(np.int64)
    hist = np.bincount(idx)
    padded = np.concatenate([[0], hist, [0]])
    peaks = np.nonzero(
        (padded[1:-1] >= padded[:-2]) & (padded[1:-1] >= padded[2:]) & (hist >= min_fraction * hist.max())
    )[0]
    k = int(peaks[0])
    sel = (idx >= k - 1) & (idx <= k + 1)
    return PlaneDistance(float(v[sel].mean()), method="histogram")


def fill_depth(depth: np.ndarray) -> np.ndarray:
    """Replace each missing reading by the nearest valid one (OpenCV labelled distance transform)."""
    cv2 = require("cv2", "vision")
    d = check_depth(depth)
    ok = _valid(d)
    if ok.all():
        return d
    if not ok.any():
        raise InputError("no valid depth reading (all non-finite or <= 0)", source="depth")
    _, nearest = cv2.distanceTransformWithLabels(
        (~ok).astype(np.uint8), cv2.DIST_L2, 3, labelType=cv2.DIST_LABEL_PIXEL
    )
    vals = np.concatenate([[0.0], d.ravel()[np.flatnonzero(ok.ravel())]]).astype(np.float32)
    return np.where(ok, d, vals[nearest]).astype(np.float32)


@dataclass(frozen=True)
class DepthSegmentation:
    """Result of Alg. 4.5: the edge map, the region labels (0 = boundary) and thresholds."""

    edges: np.ndarray
    labels: np.ndarray
    n_regions: int
    thresholds: tuple[float, float]


def depth_segmentation(
    depth: np.ndarray, *, ksize: int = 5, quartile: float = 0.25, close: int = 1
) -> DepthSegmentation:
    """Depth segmentation, Alg. 4.5.

    ``D_filter = D - blur(D)``; ``D_unsharp = D_filter * D``; Canny on ``D_unsharp`` with thresholds
    at ``quartile`` and ``1 - quartile`` of its range ``[min, max]`` (1/4 and 3/4 in the thesis);
    the regions are the 4-connected non-boundary areas (the thesis labels them with marching
    squares; connected-component labelling gives the same blobs).

    The float map is scaled to 0..255 over ``[min, max]`` for OpenCV's 8-bit Canny, so the
    thresholds become 64 and 191 grey levels; a gradient of (max - min) per pixel is 255 there.

    Parameters
    ----------
    depth : (H, W) float, missing readings allowed (filled by :func:`fill_depth` first).
    close : int
        Our addition: the edge map is dilated ``close`` times (3 x 3) before labelling, which
        closes the dotted boundaries that 8-bit Canny leaves on shallow depth steps. 0 = as in
        the thesis.
    """
    cv2 = require("cv2", "vision")
    d = fill_depth(depth)
    blur = cv2.blur(d, (ksize, ksize))
    unsharp = (d - blur) * d
    lo, hi = float(unsharp.min()), float(unsharp.max())
    span = hi - lo
    if span <= 0:
        edges = np.zeros(d.shape, bool)
        low_t = high_t = lo
    else:
        u8 = np.clip((unsharp - lo) / span * 255.0 + 0.5, 0, 255).astype(np.uint8)
        low_t = lo + quartile * span
        high_t = hi - quartile * span
        edges = cv2.Canny(u8, quartile * 255.0, (1 - quartile) * 255.0, L2gradient=True) > 0
        if close > 0:
            edges = cv2.dilate(edges.astype(np.uint8), np.ones((3, 3), np.uint8), iterations=close) > 0
    n, labels = cv2.connectedComponents((~edges).astype(np.uint8), connectivity=4, ltype=cv2.CV_32S)
    return DepthSegmentation(edges, labels, int(n - 1), (low_t, high_t))
