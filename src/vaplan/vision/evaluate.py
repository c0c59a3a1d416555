"""Scoring detections against rendered ground truth (used by the tests and the benchmark)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vaplan.vision.grasp import angle_difference

__all__ = ["ObjectScore", "FrameScore", "score_frame", "iou"]


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean masks (0 when both are empty)."""
    inter = np.logical_and(a, b).sum()
    union = np.logical_or(a, b).sum()
    return float(inter / union) if union else 0.0


@dataclass(frozen=True)
class ObjectScore:
    """Per ground-truth object: best IoU, whether detected, grasp-angle error (deg) if defined."""

    index: int
    visible_px: int
    iou: float
    detected: bool
    angle_error_deg: float | None


@dataclass(frozen=True)
class FrameScore:
    objects: tuple[ObjectScore, ...]
    n_regions: int
    false_positives: int

    @property
    def detection_rate(self) -> float:
        return sum(o.detected for o in self.objects) / max(1, len(self.objects))

    @property
    def mean_iou(self) -> float:
        return float(np.mean([o.iou for o in self.objects])) if self.objects else 0.0


def score_frame(regions, gt_masks, gt_angles, *, iou_threshold: float = 0.5, min_visible: int = 200) -> FrameScore:
    """Match regions to ground-truth objects one to one by IoU (greedy, best first).

    An object counts as detected when its matched region has IoU >= ``iou_threshold``. Objects
    with fewer than ``min_visible`` visible pixels (hidden under others) are not scored. The
    grasp-angle error is taken for detected objects whose ground truth angle is defined.
    """
    idx = [i for i, m in enumerate(gt_masks) if m.sum() >= min_visible]
    pairs = []
    for i in idx:
        for j, r in enumerate(regions):
            v = iou(gt_masks[i], r.mask)
            if v > 0:
                pairs.append((v, i, j))
    pairs.sort(reverse=True)
    used_i, used_j, best = set(), set(), {}
    for v, i, j in pairs:
        if i in used_i or j in used_j:
            continue
        used_i.add(i)
        used_j.add(j)
        best[i] = (v, j)
    out = []
    for i in idx:
        v, j = best.get(i, (0.0, -1))
        det = v >= iou_threshold
        err = None
        if det and gt_angles[i] is not None:
            err = math.degrees(angle_difference(regions[j].grasp_angle, gt_angles[i]))
        out.append(ObjectScore(i, int(gt_masks[i].sum()), v, det, err))
    matched = sum(1 for o in out if o.detected)
    return FrameScore(tuple(out), len(regions), len(regions) - matched)
