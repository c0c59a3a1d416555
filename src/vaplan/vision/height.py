"""The default detector: objects as regions raised above a robustly fitted work surface.

What a bin-picking engineer builds on an RGB-D camera looking down at a table:

1. **plane** -- RANSAC fit of the work surface on inverse depth (:func:`~vaplan.vision.plane.fit_plane`),
   tolerant of invalid readings and of a tilted camera;
2. **height map** -- every valid pixel's height above that plane (invalid pixels: unknown);
3. **seeds** -- pixels standing more than ``min_height`` above the plane, opened (3 x 3) against
   speckle; each 8-connected raised blob is one object unless it holds two or more *cores* --
   pieces left after cutting it along strong colour (Lab chroma) or height edges -- of at least
   ``min_core`` pixels each: then touching objects of similar height are split, one seed per core;
4. **the table seed** -- valid pixels within ``table_height`` of the plane, eroded by one pixel;
5. **watershed** on the colour image (OpenCV's marker flooding) from those seeds over everything
   else: the thin rim between "clearly raised" and "clearly table" (object sides, rounded edges,
   the lowest part of a capsule), edge lines between cores and every invalid pixel are given to
   the seed whose colour flood reaches them first. An invalid reading never becomes a value: it is
   a pixel of unknown height that the colour decides, so an invalid cluster on the table goes to
   the table, and one on an object to that object;
6. **merge and rims** -- touching labels of one colour are joined (the thesis' fusion rule, union-find);
   each object regrows a few pixels into table-height pixels of its own colour (thin-rim recovery);
7. **regions** -- per object label the largest 8-connected piece with its holes filled, at least
   ``min_area`` pixels and at most ``max_area_fraction`` of the image; then the region properties
   and the grasp angle along the short side of the minimal box (Eq. 4.3-4.9), as the thesis'
   pipeline computes them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vaplan.errors import require
from vaplan.vision.plane import PlaneFit, fit_plane, height_map, valid_depth

__all__ = ["HeightOptions", "detect_height", "split_seeds", "color_edges", "chromaticity", "merge_similar",
           "grow_rims"]


@dataclass(frozen=True, kw_only=True)
class HeightOptions:
    """Free parameters of the default detector (all ours; lengths in depth units, metres).

    ``min_height``: a seed pixel stands this far above the plane (objects are >= 1 cm tall; depth
    noise is 1.5-3 mm). ``table_height``: a table-seed pixel is within this of the plane.
    ``min_area`` / ``max_area_fraction``: region size limits (pixels at 640 x 480; scaled with the
    image area). ``min_core``: the smallest piece that splits a raised blob (scaled likewise).
    ``chroma_edge`` / ``height_edge``: edge thresholds, chromaticity change per pixel and height
    change per pixel (metres, on a 5 x 5 median of the heights). ``merge_chroma``: touching
    regions whose mean chromaticities differ less are one object. ``rim``: an object regrows up
    to this many pixels into table-height pixels of its own colour (the lowest part of its rim,
    which height cannot tell from the table). ``plane_threshold``: RANSAC inlier band.
    ``focal``: focal length in pixels for the reported tilt (None: a 58 degree vertical view).
    """

    min_height: float = 0.005
    table_height: float = 0.0025
    min_area: int = 150
    max_area_fraction: float = 0.25
    min_core: int = 120
    chroma_edge: float = 0.05
    height_edge: float = 0.006
    merge_chroma: float = 0.06
    rim: int = 3
    plane_threshold: float | None = None
    focal: float | None = None


def chromaticity(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normalised chromaticity ``(r, g) = (R, G) / (R + G + B)`` (float32) and the intensity
    ``(R + G + B) / 3``: a colour description that shading and shadows scale away."""
    f = np.asarray(rgb, np.float32)
    s = f[..., 0] + f[..., 1] + f[..., 2] + np.float32(1e-3)
    return np.stack([f[..., 0] / s, f[..., 1] / s], axis=-1), s / np.float32(3.0)


def color_edges(rgb: np.ndarray, threshold: float, *, min_intensity: float = 40.0, chroma=None) -> np.ndarray:
    """Strong colour edges: where the chromaticity (:func:`chromaticity`) changes by more than
    ``threshold`` per pixel (Sobel, 3 x 3 Gaussian first), among pixels brighter than
    ``min_intensity`` grey levels (the chromaticity of dark pixels is noise). Chromaticity, not
    brightness, so that shading, the darker sides of a box and shadows do not cut an object."""
    cv2 = require("cv2", "vision")
    chroma, inten = chromaticity(rgb) if chroma is None else chroma
    g = np.zeros(rgb.shape[:2], np.float32)
    for ch in range(2):
        c = cv2.GaussianBlur(np.ascontiguousarray(chroma[..., ch]), (3, 3), 0)
        gx = cv2.Sobel(c, cv2.CV_32F, 1, 0, ksize=3)
        gy = cv2.Sobel(c, cv2.CV_32F, 0, 1, ksize=3)
        g = np.maximum(g, 0.25 * np.hypot(gx, gy))
    bright = cv2.erode((inten > min_intensity).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    return (g > threshold) & bright


def merge_similar(labels: np.ndarray, n: int, rgb: np.ndarray, *, max_chroma: float,
                  min_contact: int = 4, chroma=None) -> tuple[np.ndarray, int]:
    """Join touching object labels of the same colour (the thesis' fusion idea, section 4.1.4:
    adjacent patches of one surface are one region; union-find over the adjacency graph).

    Two labels (1..n; 0 = table) are joined when they share at least ``min_contact`` 4-neighbour
    pixel pairs and their mean chromaticities differ by less than ``max_chroma``."""
    from vaplan.vision.fusion import UnionFind

    if n < 2:
        return labels, n
    chroma = (chromaticity(rgb) if chroma is None else chroma)[0]
    flat = labels.ravel()
    counts = np.bincount(flat, minlength=n + 1).astype(np.float64)
    mean = np.stack([np.bincount(flat, weights=chroma[..., c].ravel(), minlength=n + 1) for c in range(2)],
                    axis=1) / np.maximum(counts, 1)[:, None]
    pairs = []
    for a, b in ((labels[:, :-1], labels[:, 1:]), (labels[:-1, :], labels[1:, :])):
        sel = (a != b) & (a > 0) & (b > 0)
        lo, hi = np.minimum(a[sel], b[sel]), np.maximum(a[sel], b[sel])
        pairs.append(lo.astype(np.int64) * (n + 1) + hi)
    keys, cnt = np.unique(np.concatenate(pairs), return_counts=True)
    uf = UnionFind(n + 1)
    for key, c in zip(keys, cnt, strict=True):
        i, j = divmod(int(key), n + 1)
        if c >= min_contact and float(np.hypot(*(mean[i] - mean[j]))) < max_chroma:
            uf.union(i, j)
    roots = uf.roots()
    roots[0] = 0
    _, comp = np.unique(roots, return_inverse=True)  # table (root 0) stays 0
    return comp.astype(np.int32)[labels], int(comp.max())


def split_seeds(raised: np.ndarray, edges: np.ndarray, min_core: int) -> tuple[np.ndarray, int]:
    """Seeds (int32 labels 1..n, 0 = none) from a raised mask: one per 8-connected blob, or one
    per core (blob minus dilated ``edges``, 4-connected pieces >= ``min_core`` px) when a blob
    holds two or more cores."""
    cv2 = require("cv2", "vision")
    nb, blobs, bstats, _ = cv2.connectedComponentsWithStats(raised.astype(np.uint8), connectivity=8)
    cut = raised & ~(cv2.dilate(edges.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0)
    nc, cores, cstats, _ = cv2.connectedComponentsWithStats(cut.astype(np.uint8), connectivity=4)
    big = np.nonzero(cstats[1:, cv2.CC_STAT_AREA] >= min_core)[0] + 1
    # the blob each big core lies in
    owner = np.zeros(nc, np.int64)
    if big.size:
        flat_c = cores.ravel()
        flat_b = blobs.ravel()
        first = np.full(nc, -1, np.int64)
        pos = np.flatnonzero(np.isin(flat_c, big))
        lab = flat_c[pos]
        first[lab[::-1]] = pos[::-1]
        owner[big] = flat_b[first[big]]
    per_blob = np.bincount(owner[big], minlength=nb) if big.size else np.zeros(nb, np.int64)
    seeds = np.zeros(raised.shape, np.int32)
    n = 0
    lut_core = np.zeros(nc, np.int32)
    lut_blob = np.zeros(nb, np.int32)
    for b in range(1, nb):
        if per_blob[b] >= 2:
            for k in big[owner[big] == b]:
                n += 1
                lut_core[k] = n
        else:
            n += 1
            lut_blob[b] = n
    seeds = np.where(lut_blob[blobs] > 0, lut_blob[blobs], lut_core[cores]).astype(np.int32)
    return seeds, n


def grow_rims(labels: np.ndarray, n: int, chroma, *, steps: int, max_chroma: float,
              min_intensity: float = 40.0) -> np.ndarray:
    """Thin-rim recovery: each object label (1..n) grows ``steps`` times by one pixel into table
    pixels (label 0) whose chromaticity is within ``max_chroma`` of the object's mean colour."""
    cv2 = require("cv2", "vision")
    if n == 0 or steps <= 0:
        return labels
    ch, inten = chroma
    flat = labels.ravel()
    counts = np.maximum(np.bincount(flat, minlength=n + 1), 1).astype(np.float64)
    mean = np.stack([np.bincount(flat, weights=ch[..., c].ravel(), minlength=n + 1) for c in range(2)],
                    axis=1) / counts[:, None]
    k3 = np.ones((3, 3), np.uint8)
    bright = inten > min_intensity
    lab = labels.copy()
    for _ in range(steps):
        nb = cv2.dilate(lab.astype(np.float32), k3).astype(np.int32)  # a neighbouring object's label
        cand = (lab == 0) & (nb > 0) & bright
        if not cand.any():
            break
        m = mean[nb[cand]]
        close = np.hypot(ch[..., 0][cand] - m[:, 0], ch[..., 1][cand] - m[:, 1]) < max_chroma
        idx = np.flatnonzero(cand.ravel())[close]
        if idx.size == 0:
            break
        lab.ravel()[idx] = nb.ravel()[idx]
    return lab


def _scaled(px: int, shape: tuple[int, int]) -> int:
    return max(1, int(round(px * shape[0] * shape[1] / (640 * 480))))


def detect_height(rgb: np.ndarray, depth: np.ndarray, o: HeightOptions) -> tuple[list, PlaneFit]:
    """The default detector (module docstring). Returns ``(regions, plane)``; the regions unsorted."""
    cv2 = require("cv2", "vision")
    from vaplan.vision.pipeline import region_from_mask

    d = np.asarray(depth, np.float32)
    plane = fit_plane(d, threshold=o.plane_threshold, focal=o.focal)
    hm = height_map(d, plane)
    ok = valid_depth(d)
    h, w = d.shape
    with np.errstate(invalid="ignore"):
        raised = ok & (hm > o.min_height)
        table = ok & (hm < o.table_height)
    k3 = np.ones((3, 3), np.uint8)
    raised = cv2.morphologyEx(raised.astype(np.uint8), cv2.MORPH_OPEN, k3) > 0
    rows = np.flatnonzero(raised.any(axis=1))
    if rows.size == 0:
        return [], plane
    cols = np.flatnonzero(raised.any(axis=0))
    # everything else runs on the crop around the raised pixels (plus a margin for the rims);
    # the rest of the image is table
    m = max(8, int(0.03 * max(h, w)))
    y0, y1 = max(0, rows[0] - m), min(h, rows[-1] + m + 1)
    x0, x1 = max(0, cols[0] - m), min(w, cols[-1] + m + 1)
    roi = (slice(y0, y1), slice(x0, x1))
    c_rgb, c_ok, c_hm = np.ascontiguousarray(rgb[roi]), ok[roi], hm[roi]
    c_raised, c_table = raised[roi], table[roi]
    # height edges: steps between objects of different heights (unknown where a reading is missing)
    chroma = chromaticity(c_rgb)
    hz = cv2.medianBlur(np.where(c_ok, c_hm, 0.0).astype(np.float32), 5)
    gx = cv2.Sobel(hz, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(hz, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    near_bad = cv2.dilate((~c_ok).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    edges = ((np.hypot(gx, gy) > o.height_edge) & ~near_bad) | color_edges(c_rgb, o.chroma_edge, chroma=chroma)
    seeds, n = split_seeds(c_raised, edges, _scaled(o.min_core, (h, w)))
    if n == 0:
        return [], plane
    markers = seeds + 1  # table = 1, objects 2..n+1, unknown 0
    markers[seeds == 0] = 0
    table_seed = cv2.erode(c_table.astype(np.uint8), k3, borderType=cv2.BORDER_REPLICATE) > 0
    markers[table_seed & (seeds == 0)] = 1
    # the crop's border is table (the raised pixels lie at least the margin inside, or at the image edge)
    border = np.zeros(markers.shape, bool)
    border[[0, -1], :] = True
    border[:, [0, -1]] = True
    markers[border & (seeds == 0)] = 1
    img = cv2.GaussianBlur(c_rgb[:, :, ::-1].copy(), (3, 3), 0)
    cv2.watershed(img, markers)
    # watershed lines (-1): a line pixel low over the plane is table, any other goes to the
    # neighbouring object (the max label of its 3 x 3 neighbourhood)
    lines = markers == -1
    if lines.any():
        grown = cv2.dilate(np.maximum(markers, 0).astype(np.float32), k3).astype(np.int32)
        with np.errstate(invalid="ignore"):
            low = c_ok & (c_hm < o.min_height)
        markers[lines] = np.where(low[lines], 1, grown[lines])
    lab = np.maximum(markers - 1, 0)  # 0 table, 1..n objects
    lab, n = merge_similar(lab, n, c_rgb, max_chroma=o.merge_chroma, chroma=chroma)
    if o.rim > 0:
        lab = grow_rims(lab, n, chroma, steps=o.rim, max_chroma=o.merge_chroma)
    min_area = _scaled(o.min_area, (h, w))
    ndi = require("scipy.ndimage", "vision")
    slices = ndi.find_objects(np.maximum(lab, 0))
    regions = []
    for k, sl in enumerate(slices, start=1):
        if sl is None:
            continue
        sub = lab[sl] == k
        area = int(sub.sum())
        if area < min_area or area > o.max_area_fraction * h * w:
            continue
        nc, cc, stats, _ = cv2.connectedComponentsWithStats(sub.astype(np.uint8), connectivity=8)
        if nc > 2:
            sub = cc == (1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA])))
        sub = ndi.binary_fill_holes(sub)
        if sub.sum() < min_area:
            continue
        mask = np.zeros((h, w), bool)
        mask[y0 + sl[0].start:y0 + sl[0].stop, x0 + sl[1].start:x0 + sl[1].stop] = sub
        r = region_from_mask(mask, d, plane.distance)
        hv = c_hm[sl][sub]
        hv = hv[np.isfinite(hv)]
        height = float(np.median(hv)) if hv.size else math.nan
        regions.append(_with_height(r, height))
    return regions, plane


def _with_height(r, height: float):
    from dataclasses import replace

    return replace(r, height=height)
