"""The full bin-picking perception of thesis section 4.1.1: regions, plane distance, grasp angles.

``detect(rgb, depth)`` = colour segmentation (Alg. 4.1-4.4) + depth segmentation (Alg. 4.5) ->
colour-depth fusion (section 4.1.4) -> drop the work surface and specks -> region properties
(centroid, area, bounding box via contours) -> grasp angle (Eq. 4.3-4.9).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vaplan.errors import InputError, require
from vaplan.vision.color import color_segmentation
from vaplan.vision.depth import check_depth, depth_segmentation, fill_depth, plane_distance
from vaplan.vision.fusion import fuse
from vaplan.vision.grasp import RotatedBox, grasp_from_box, mask_points, min_area_box

__all__ = ["Region", "DetectOptions", "detect", "select_target", "region_from_mask"]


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
    height : plane distance minus ``depth``: how far the surface stands above the work surface.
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
    """Free parameters of :func:`detect`; defaults are the thesis' values where it gives any.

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
    """Region properties of one mask: centroid, area, bbox, minimal box, grasp angle."""
    ys, xs = np.nonzero(mask)
    if xs.size == 0:
        raise InputError("empty region mask", source="mask")
    box = min_area_box(mask_points(mask))
    d = math.nan
    if depth is not None:
        vals = depth[mask]
        vals = vals[np.isfinite(vals) & (vals > 0)]
        if vals.size:
            d = float(np.median(vals))
    return Region(
        mask=mask,
        centroid=(float(xs.mean()), float(ys.mean())),
        area=int(xs.size),
        grasp_angle=grasp_from_box(box.corners),
        bbox=(int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max())),
        box=box,
        depth=d,
        height=plane - d if not math.isnan(plane) else math.nan,
    )


def detect(rgb: np.ndarray, depth: np.ndarray, options: DetectOptions | None = None) -> list[Region]:
    """Detect graspable object surfaces in an RGB-D frame (thesis section 4.1.1-4.1.5).

    Parameters
    ----------
    rgb : (H, W, 3) uint8
    depth : (H, W) float32, metres along the optical axis; non-finite or <= 0 = no reading.
    options : DetectOptions, optional

    Returns
    -------
    list of Region
        Sorted by distance of the centroid to the image centre (nearest first, the order
        :func:`select_target` uses).

    Raises
    ------
    InputError
        If the shapes or dtypes are wrong, or the depth image has no valid reading.
    """
    cv2 = require("cv2", "vision")
    o = options or DetectOptions()
    d = check_depth(depth)
    rgb = np.asarray(rgb)
    if rgb.shape[:2] != d.shape:
        raise InputError(f"rgb is {rgb.shape[:2]} but depth is {d.shape}", source="depth")
    cseg = color_segmentation(
        rgb,
        blur_steps=o.blur_steps,
        gamma_ksize=o.gamma_ksize,
        complexity_window=o.complexity_window,
        unsharp_ksize=o.unsharp_ksize,
    )
    plane = plane_distance(d, bin_width=o.bin_width)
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
        return []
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
    cx, cy = (w - 1) / 2, (h - 1) / 2
    regions.sort(key=lambda r: math.hypot(r.centroid[0] - cx, r.centroid[1] - cy))
    return regions


def select_target(regions: list[Region], image_shape: tuple[int, ...]) -> Region | None:
    """Target selection (section 4.1.1): the region whose centroid is nearest the image centre."""
    if not regions:
        return None
    h, w = image_shape[:2]
    cx, cy = (w - 1) / 2, (h - 1) / 2
    return min(regions, key=lambda r: math.hypot(r.centroid[0] - cx, r.centroid[1] - cy))
