"""Colour and depth fusion, thesis section 4.1.4 (Fig. 4.6).

Colour patches are joined into graspable surfaces when (1) the bounding box of one meets the
neighbourhood ``N(P)`` of the other and (2) the modal depth region inside both is the same. The
connected components of that adjacency graph are found with union-find, i.e. Kruskal's algorithm
on edge weights 1 (adjacent) / 0 (not), as the thesis does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vaplan.errors import require

__all__ = ["UnionFind", "Patches", "patch_stats", "neighbourhood", "fuse"]


class UnionFind:
    """Disjoint sets with path halving and union by size (Kruskal's component bookkeeping)."""

    def __init__(self, n: int):
        self.parent = np.arange(n, dtype=np.int64)
        self.size = np.ones(n, dtype=np.int64)

    def find(self, a: int) -> int:
        p = self.parent
        while p[a] != a:
            p[a] = p[p[a]]
            a = int(p[a])
        return a

    def union(self, a: int, b: int) -> bool:
        ra, rb = self.find(a), self.find(b)
        if ra == rb:
            return False
        if self.size[ra] < self.size[rb]:
            ra, rb = rb, ra
        self.parent[rb] = ra
        self.size[ra] += self.size[rb]
        return True

    def roots(self) -> np.ndarray:
        return np.array([self.find(i) for i in range(len(self.parent))], dtype=np.int64)


@dataclass(frozen=True)
class Patches:
    """Per colour patch (label 1..n; row i is label i + 1): box, area, modal depth label."""

    boxes: np.ndarray  # (n, 4) x0, y0, x1, y1 inclusive
    areas: np.ndarray
    depth_mode: np.ndarray  # modal depth label inside the patch (0 = boundary)


def patch_stats(color_labels: np.ndarray, n: int, depth_labels: np.ndarray) -> Patches:
    """Bounding boxes, areas and ``mode(C_seg[P] ∩ D_seg[P])`` for every colour patch."""
    cl = color_labels.ravel()
    dl = depth_labels.ravel().astype(np.int64)
    sel = cl > 0
    cl, dl = cl[sel].astype(np.int64), dl[sel]
    h, w = color_labels.shape
    ys, xs = np.divmod(np.nonzero(sel)[0], w)
    x0 = np.full(n + 1, w, np.int64)
    y0 = np.full(n + 1, h, np.int64)
    x1 = np.full(n + 1, -1, np.int64)
    y1 = np.full(n + 1, -1, np.int64)
    np.minimum.at(x0, cl, xs)
    np.minimum.at(y0, cl, ys)
    np.maximum.at(x1, cl, xs)
    np.maximum.at(y1, cl, ys)
    areas = np.bincount(cl, minlength=n + 1)
    # modal depth label per patch: count (patch, depth) pairs, keep the largest per patch
    key = cl * (int(dl.max()) + 1 if dl.size else 1) + dl
    uk, counts = np.unique(key, return_counts=True)
    base = int(dl.max()) + 1 if dl.size else 1
    pk, dk = np.divmod(uk, base)
    order = np.lexsort((-counts, pk))
    first = np.ones(order.size, bool)
    first[1:] = pk[order][1:] != pk[order][:-1]
    mode = np.zeros(n + 1, np.int64)
    mode[pk[order][first]] = dk[order][first]
    boxes = np.stack([x0, y0, x1, y1], axis=1)[1:]
    return Patches(boxes, areas[1:], mode[1:])


def neighbourhood(box: np.ndarray, image_area: int, *, margin: float = 2.0) -> np.ndarray:
    """The neighbourhood ``N(P)`` of section 4.1.4: ``B_P`` scaled by ``1 + |B_P| / |C_image|``.

    The box is scaled about its centre, then grown by ``margin`` pixels (our addition: the scale
    alone hardly grows small boxes, and patches on either side of a 1-2 pixel edge line must be
    able to meet). ``box`` is ``(..., 4)`` = x0, y0, x1, y1.
    """
    box = np.asarray(box, np.float64)
    bw = box[..., 2] - box[..., 0] + 1
    bh = box[..., 3] - box[..., 1] + 1
    s = 1.0 + (bw * bh) / float(image_area)
    cx = 0.5 * (box[..., 0] + box[..., 2])
    cy = 0.5 * (box[..., 1] + box[..., 3])
    hw = 0.5 * bw * s + margin
    hh = 0.5 * bh * s + margin
    return np.stack([cx - hw, cy - hh, cx + hw, cy + hh], axis=-1)


def fuse(
    color_labels: np.ndarray,
    n_patches: int,
    depth_labels: np.ndarray,
    *,
    margin: float = 2.0,
    fill_gap: int = 2,
) -> tuple[np.ndarray, int]:
    """Join colour patches into surfaces, section 4.1.4.

    Patches P, P' are adjacent when ``B_P' ∩ N(P) ≠ {}`` and their modal depth labels agree (and
    are not the depth boundary label 0). Components of the adjacency graph (union-find) are the
    fused regions. Edge pixels left between fused patches are given the label of the nearest
    patch pixel within ``fill_gap`` pixels (so a region's mask is not striped by its own
    internal colour edges).

    Returns
    -------
    labels : (H, W) int32, 0 = none, 1..m = fused region
    m : int
    """
    cv2 = require("cv2", "vision")
    h, w = color_labels.shape
    if n_patches == 0:
        return np.zeros((h, w), np.int32), 0
    pt = patch_stats(color_labels, n_patches, depth_labels)
    uf = UnionFind(n_patches)
    nb = neighbourhood(pt.boxes, h * w, margin=margin)
    modes = pt.depth_mode
    for m in np.unique(modes):
        if m == 0:
            continue
        idx = np.nonzero(modes == m)[0]
        if idx.size < 2:
            continue
        b = pt.boxes[idx].astype(np.float64)
        n_ = nb[idx]
        # B_P' ∩ N(P) ≠ {} for every ordered pair (i = P, j = P')
        hit = (
            (b[None, :, 0] <= n_[:, None, 2])
            & (b[None, :, 2] >= n_[:, None, 0])
            & (b[None, :, 1] <= n_[:, None, 3])
            & (b[None, :, 3] >= n_[:, None, 1])
        )
        ii, jj = np.nonzero(np.triu(hit | hit.T, k=1))
        for a, c in zip(idx[ii], idx[jj], strict=True):
            uf.union(int(a), int(c))
    roots = uf.roots()
    _, comp = np.unique(roots, return_inverse=True)
    lut = np.concatenate([[0], comp + 1]).astype(np.int32)
    labels = lut[color_labels]
    if fill_gap > 0:
        holes = labels == 0
        if holes.any():
            dist, nearest = cv2.distanceTransformWithLabels(
                holes.astype(np.uint8), cv2.DIST_L2, 3, labelType=cv2.DIST_LABEL_PIXEL
            )
            # map the index of each nearest zero pixel back to that pixel's label
            zero_pix = np.flatnonzero(~holes.ravel())
            src = labels.ravel()[zero_pix]
            lab_of_idx = np.concatenate([[0], src]).astype(np.int32)
            fill = lab_of_idx[nearest]
            labels = np.where(holes & (dist <= fill_gap), fill, labels).astype(np.int32)
    return labels, int(comp.max() + 1)
