"""Bin-picking perception: ``detect(rgb, depth, method=...)`` -> regions with grasp angles.

Methods (:data:`METHODS`; the result's ``method`` says which ran):

- ``"height"`` (default): robust plane fit of the work surface, height-above-plane map, objects as
  raised regions split at colour / height edges, rims and invalid pixels given by a colour
  watershed (:mod:`vaplan.vision.height`);
- ``"thesis"``: thesis section 4.1.1 as published -- colour segmentation (Alg. 4.1-4.4) + depth
  segmentation (Alg. 4.5) -> colour-depth fusion (section 4.1.4) -> drop the work surface
  (histogram plane distance) and specks.

Both end in the same region properties (centroid, area, bounding box via contours) and grasp angle
(Eq. 4.3-4.9).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vaplan.errors import InputError, require
from vaplan.vision.color import color_segmentation
from vaplan.vision.depth import check_depth, depth_segmentation, fill_depth, plane_distance
from vaplan.vision.fusion import fuse
from vaplan.vision.grasp import RotatedBox, grasp_from_box, mask_points, min_area_box
from vaplan.vision.height import HeightOptions, detect_height
from vaplan.vision.plane import PlaneFit

__all__ = ["Region", "Detections", "DetectOptions", "HeightOptions", "METHODS", "detect", "select_target",
           "region_from_mask"]


@dataclass(frozen=True)
class Region:
    """One detected surface patch.

    Attributes
    ----------
    mask : (H, W) bool
    centroid : (x, y) = (column, row), pixels.
    area : pixels.
    grasp_angle : radians, image coordinates, along the short side of the minimal box (the
        direction the fingers close), wrapped to (-pi/2, pi/2].
    bbox : (x0, y0, x1, y1) inclusive pixel bounds.
    box : the minimal (rotated) bounding box.
    depth : median depth of the region (depth units), ``nan`` without depth.
    height : how far the surface stands above the work surface: the median height above the
        fitted plane (``"height"``) or the plane distance minus ``depth`` (``"thesis"``).
    """

    mask: np.ndarray = field(repr=False)
    centroid: tuple[float, float]
    area: int
    grasp_angle: float
    bbox: tuple[int, int, int, int]
    box: RotatedBox = field(repr=False)
    depth: float = math.nan
    height: float = math.nan

    @property
    def elongation(self) -> float:
        """Long side over short side of the minimal box (1 = square or round)."""
        lo, hi = sorted((self.box.w, self.box.h))
        return hi / lo if lo > 0 else math.inf


@dataclass(frozen=True, kw_only=True)
class DetectOptions:
    """Free parameters of the ``"thesis"`` method; defaults are the thesis' values where it gives any.

    ``min_height``, ``min_area`` and ``rim`` are ours: a region whose median depth is within
    ``min_height`` of the plane distance is the work surface, patches under ``min_area`` pixels
    are noise, and a kept region regrows up to ``rim`` pixels into raised (above-table) pixels
    not claimed by another region, recovering the boundary pixels the edge lines took.
    """

    blur_steps: int = 3
    gamma_ksize: int = 5
    complexity_window: int = 7
    unsharp_ksize: int = 5
    depth_ksize: int = 5
    depth_quartile: float = 0.25
    depth_close: int = 1
    bin_width: float | None = None
    margin: float = 2.0
    fill_gap: int = 2
    min_height: float = 0.008
    min_area: int = 150
    max_area_fraction: float = 0.25
    rim: int = 2


def region_from_mask(mask: np.ndarray, depth: np.ndarray | None = None, plane: float = math.nan) -> Region:
    """Region properties of one mask: centroid, area, bbox, minimal box, grasp angle.

    The work is done on the mask's bounding crop (the minimal box of its outer contour, Eq.
    4.3-4.9 for the angle), so many small regions of a large image stay cheap."""
    mask = np.asarray(mask, bool)
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        raise InputError("empty region mask", source="mask")
    cols = np.flatnonzero(mask.any(axis=0))
    y0, y1, x0, x1 = int(rows[0]), int(rows[-1]), int(cols[0]), int(cols[-1])
    sub = mask[y0:y1 + 1, x0:x1 + 1]
    ys, xs = np.nonzero(sub)
    pts = mask_points(sub) + np.array([x0, y0], np.float64)
    box = min_area_box(pts)
    d = math.nan
    if depth is not None:
        vals = depth[y0:y1 + 1, x0:x1 + 1][sub]
        with np.errstate(invalid="ignore"):
            vals = vals[np.isfinite(vals) & (vals > 0)]
        if vals.size:
            d = float(np.median(vals))
    return Region(
        mask=mask,
        centroid=(float(xs.mean()) + x0, float(ys.mean()) + y0),
        area=int(xs.size),
        grasp_angle=grasp_from_box(box.corners),
        bbox=(x0, y0, x1, y1),
        box=box,
        depth=d,
        height=plane - d if not math.isnan(plane) else math.nan,
    )


def _detect_thesis(rgb: np.ndarray, d: np.ndarray, o: DetectOptions) -> tuple[list[Region], PlaneFit | None]:
    """Thesis section 4.1.1-4.1.5 as published (module docstring); regions unsorted."""
    cv2 = require("cv2", "vision")
    cseg = color_segmentation(
        rgb,
        blur_steps=o.blur_steps,
        gamma_ksize=o.gamma_ksize,
        complexity_window=o.complexity_window,
        unsharp_ksize=o.unsharp_ksize,
    )
    plane = float(plane_distance(d, method="histogram", bin_width=o.bin_width))
    dfill = fill_depth(d)
    dseg = depth_segmentation(
        dfill, ksize=o.depth_ksize, quartile=o.depth_quartile, close=o.depth_close
    )
    # Patches are the cells of the overlay C_seg[P] ∩ D_seg[P]: colour patches split where a depth
    # boundary crosses them (a colour patch leaking through a gap in its edges into the table
    # would otherwise drag its object into the background).
    n_cells, cells = cv2.connectedComponents(
        (~(cseg.edges | dseg.edges)).astype(np.uint8), connectivity=4, ltype=cv2.CV_32S
    )
    labels, m = fuse(cells, int(n_cells - 1), dseg.labels, margin=o.margin, fill_gap=o.fill_gap)
    if m == 0:
        return [], None
    ndi = require("scipy.ndimage", "vision")
    counts = np.bincount(labels.ravel(), minlength=m + 1)[1:]
    h, w = d.shape
    cand = np.nonzero((counts >= o.min_area) & (counts <= o.max_area_fraction * h * w))[0]
    slices = ndi.find_objects(labels)
    raised = dfill < plane - 0.5 * o.min_height
    claimed = np.zeros((h, w), bool)
    regions = []
    for k in cand:
        sl = slices[k]
        sub = labels[sl] == (k + 1)
        if float(np.median(dfill[sl][sub])) >= plane - o.min_height:
            continue  # the work surface
        # keep the largest 8-connected piece (gap filling can join specks)
        n, cc, stats, _ = cv2.connectedComponentsWithStats(sub.astype(np.uint8), connectivity=8)
        if n > 2:
            sub = cc == (1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA])))
        if sub.sum() < o.min_area:
            continue
        mask = np.zeros((h, w), bool)
        mask[sl] = sub
        if o.rim > 0:  # give back the rim lost to the edge lines, where the surface is raised
            grown = cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8), iterations=o.rim) > 0
            mask |= grown & raised & ~claimed
        claimed |= mask
        regions.append(region_from_mask(mask, d, plane))
    return regions, None


class Detections(list):
    """The regions :func:`detect` found (a list of :class:`Region`, nearest the image centre first)
    and how: ``method`` (the method that ran) and ``plane`` (the fitted work surface,
    :class:`~vaplan.vision.plane.PlaneFit`, or ``None`` for ``"thesis"``, which uses the histogram
    distance only)."""

    def __init__(self, regions=(), *, method: str, plane: PlaneFit | None = None) -> None:
        super().__init__(regions)
        self.method = method
        self.plane = plane

    def __repr__(self) -> str:
        return f"Detections({len(self)} regions, method={self.method!r})"


#: ``name -> (implementation, options class)``; a new method is a private function plus an entry.
METHODS: dict[str, tuple[Callable[..., Any], type]] = {
    "height": (detect_height, HeightOptions),
    "thesis": (_detect_thesis, DetectOptions),
}


def detect(
    rgb: np.ndarray,
    depth: np.ndarray,
    method: str | DetectOptions | HeightOptions | None = "height",
    *,
    options: DetectOptions | HeightOptions | None = None,
) -> Detections:
    """Detect graspable object surfaces in an RGB-D frame.

    Parameters
    ----------
    rgb : (H, W, 3) uint8
    depth : (H, W) float, metres along the optical axis (integer depth: millimetres, which
        ``"height"`` converts to metres for its regions' ``depth``); invalid readings
        (0, negative, NaN, +/-inf) allowed anywhere: they are masked, never filled with a value.
    method : {"height", "thesis"}
        ``"height"`` (default): plane fit + height above it + colour watershed
        (:mod:`vaplan.vision.height`); ``"thesis"``: Alg. 4.1-4.5 + fusion (section 4.1.1-4.1.5).
        An options object may stand here for its method (``detect(rgb, depth, DetectOptions())``
        runs ``"thesis"``); ``None`` = the method of ``options``, else ``"height"``.
    options : HeightOptions or DetectOptions, optional
        The chosen method's parameters (its defaults when omitted).

    Returns
    -------
    Detections
        A list of :class:`Region`, sorted by distance of the centroid to the image centre (nearest
        first, the order :func:`select_target` uses), with ``.method`` and ``.plane``.

    Raises
    ------
    InputError
        If the shapes or dtypes are wrong, the depth image has no valid reading, the method is
        unknown or the options belong to another method.

    Examples
    --------
    >>> import numpy as np
    >>> depth = np.full((120, 160), 0.6, np.float32); depth[40:70, 50:110] = 0.57
    >>> rgb = np.full((120, 160, 3), 200, np.uint8); rgb[40:70, 50:110] = (200, 30, 30)
    >>> found = detect(rgb, depth)
    >>> found.method, len(found), found[0].bbox, round(found[0].height, 3)
    ('height', 1, (50, 40, 109, 69), 0.03)
    """
    if isinstance(method, (DetectOptions, HeightOptions)):
        options, method = method, None
    if method is None:  # the options' method, else the default
        method = "thesis" if isinstance(options, DetectOptions) else "height"
    try:
        fn, opt_cls = METHODS[method]
    except (KeyError, TypeError):
        raise InputError(f"unknown detect method {method!r}; choose from {', '.join(map(repr, METHODS))}",
                         place="method") from None
    if options is None:
        options = opt_cls()
    elif not isinstance(options, opt_cls):
        raise InputError(f"method {method!r} takes {opt_cls.__name__}, got {type(options).__name__}",
                         place="options")
    d = check_depth(depth)
    if not np.asarray(rgb).ndim == 3:
        raise InputError(f"expected an H x W x 3 image, got shape {np.asarray(rgb).shape}", source="rgb")
    rgb = np.asarray(rgb)
    if rgb.dtype != np.uint8:
        raise InputError(f"expected dtype uint8, got {rgb.dtype}", source="rgb")
    if rgb.shape[:2] != d.shape:
        raise InputError(f"rgb is {rgb.shape[:2]} but depth is {d.shape}", source="depth")
    if method == "height" and np.issubdtype(np.asarray(depth).dtype, np.integer):
        d = d * np.float32(0.001)  # integer depth is millimetres; this method works in metres
    regions, plane = fn(rgb, d, options)
    h, w = d.shape
    cx, cy = (w - 1) / 2, (h - 1) / 2
    regions.sort(key=lambda r: math.hypot(r.centroid[0] - cx, r.centroid[1] - cy))
    return Detections(regions, method=method, plane=plane)


def select_target(regions: list[Region], image_shape: tuple[int, ...]) -> Region | None:
    """Target selection (Sec. 4.1.1): the region whose centroid is nearest the image centre.

    Parameters
    ----------
    regions : list of Region
        The candidate regions.
    image_shape : tuple of int
        The image's shape, ``(height, width, ...)``.

    Returns
    -------
    Region or None
        The target, or None when there are no regions.
    """
    if not regions:
        return None
    h, w = image_shape[:2]
    cx, cy = (w - 1) / 2, (h - 1) / 2
    return min(regions, key=lambda r: math.hypot(r.centroid[0] - cx, r.centroid[1] - cy))
