"""Histogram-matching object recogniser of thesis Ch. 2 (section 2.5.2).

The thesis names the method only ("object recognition ... implements histogram-matching"); this is
the classic form: a hue-saturation histogram per known object, compared with the Bhattacharyya
distance, nearest model wins, rejected above ``max_distance``.

Example
-------
>>> import numpy as np
>>> from vaplan.vision import HistogramRecogniser
>>> red = np.zeros((8, 8, 3), np.uint8); red[..., 0] = 200
>>> blue = np.zeros((8, 8, 3), np.uint8); blue[..., 2] = 200
>>> rec = HistogramRecogniser().add("red", red).add("blue", blue)
>>> rec.recognise(red).name
'red'
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vaplan.errors import InputError, require

__all__ = ["Recognition", "HistogramRecogniser", "hs_histogram"]


def hs_histogram(rgb: np.ndarray, mask: np.ndarray | None = None, *, bins: tuple[int, int] = (16, 8)) -> np.ndarray:
    """Normalised hue-saturation histogram (OpenCV HSV; hue 0..180, saturation 0..256)."""
    cv2 = require("cv2", "vision")
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise InputError(f"expected an H x W x 3 uint8 image, got {rgb.shape} {rgb.dtype}", source="rgb")
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    m = None
    if mask is not None:
        mask = np.asarray(mask, bool)
        if mask.shape != rgb.shape[:2]:
            raise InputError(f"mask is {mask.shape}, image is {rgb.shape[:2]}", source="mask")
        if not mask.any():
            raise InputError("mask selects no pixel", source="mask")
        m = mask.astype(np.uint8)
    hist = cv2.calcHist([hsv], [0, 1], m, list(bins), [0, 180, 0, 256])
    total = float(hist.sum())
    return (hist / total).astype(np.float32) if total > 0 else hist


@dataclass(frozen=True)
class Recognition:
    """``name`` of the best model (``None`` when rejected), its distance, and all distances."""

    name: str | None
    distance: float
    distances: dict[str, float] = field(default_factory=dict)


class HistogramRecogniser:
    """Nearest-histogram classifier (Ch. 2's object recognition module).

    Parameters
    ----------
    bins : hue and saturation bin counts.
    max_distance : Bhattacharyya distance above which the best match is rejected.
    """

    def __init__(self, *, bins: tuple[int, int] = (16, 8), max_distance: float = 0.7):
        self.bins = bins
        self.max_distance = max_distance
        self.models: dict[str, np.ndarray] = {}

    def add(self, name: str, rgb: np.ndarray, mask: np.ndarray | None = None) -> HistogramRecogniser:
        """Add (or average into) the model ``name`` from an image and optional mask."""
        h = hs_histogram(rgb, mask, bins=self.bins)
        if name in self.models:
            h = 0.5 * (self.models[name] + h)
        self.models[name] = h
        return self

    def distances(self, rgb: np.ndarray, mask: np.ndarray | None = None) -> dict[str, float]:
        cv2 = require("cv2", "vision")
        h = hs_histogram(rgb, mask, bins=self.bins)
        return {
            n: float(cv2.compareHist(m, h, cv2.HISTCMP_BHATTACHARYYA)) for n, m in self.models.items()
        }

    def recognise(self, rgb: np.ndarray, mask: np.ndarray | None = None) -> Recognition:
        """Best model for the masked pixels; ``name=None`` when none is within ``max_distance``."""
        if not self.models:
            raise InputError("the recogniser has no model; add() some first", source="recogniser")
        ds = self.distances(rgb, mask)
        best = min(ds, key=ds.__getitem__)
        name = best if ds[best] <= self.max_distance else None
        return Recognition(name, ds[best], ds)
