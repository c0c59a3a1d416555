"""Single-target tracking between frames (thesis section 4.1.7, Fig. 4.9).

The thesis tracks one item with a Haar cascade trained for that item. Here tracking is
*tracking by detection* behind a small :class:`Detector` interface: any object with
``detect(rgb, depth) -> list[Detection]`` plugs in. Two detectors ship:

- :class:`CascadeDetector`, an OpenCV ``CascadeClassifier`` (give it a trained cascade XML, as the
  thesis' per-object classifiers of Fig. 4.9; OpenCV's bundled face cascades work for testing);
- :class:`RegionDetector`, :func:`vaplan.vision.detect` regions, optionally filtered by the
  histogram recogniser to one object name.

:class:`SingleTargetTracker` gates detections around the predicted position (constant-velocity
prediction), keeps the nearest one, and when the detector misses, falls back to normalised
cross-correlation template matching (``cv2.matchTemplate``) near the last box for up to
``max_coast`` frames before declaring the target lost.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from vaplan._checks import reject
from vaplan.errors import InputError, require

__all__ = [
    "Detection",
    "Detector",
    "CascadeDetector",
    "RegionDetector",
    "TrackState",
    "SingleTargetTracker",
]


@dataclass(frozen=True)
class Detection:
    """An axis-aligned box ``(x, y, w, h)`` in pixels with a score (higher is better)."""

    box: tuple[int, int, int, int]
    score: float = 1.0

    @property
    def center(self) -> tuple[float, float]:
        x, y, w, h = self.box
        return (x + w / 2.0, y + h / 2.0)


@runtime_checkable
class Detector(Protocol):
    """Anything that finds candidate target boxes in a frame."""

    def detect(self, rgb: np.ndarray, depth: np.ndarray | None = None) -> list[Detection]: ...


class CascadeDetector:
    """A Haar/LBP cascade (``cv2.CascadeClassifier``) as a :class:`Detector` (Fig. 4.9)."""

    def __init__(self, cascade_xml: str, *, scale_factor: float = 1.1, min_neighbors: int = 4,
                 min_size: tuple[int, int] = (24, 24)):
        cv2 = require("cv2", "vision")
        if not hasattr(cv2, "CascadeClassifier"):  # OpenCV 5 moved cascades out of the main build
            raise InputError(
                f"this OpenCV ({cv2.__version__}) has no CascadeClassifier; install an OpenCV "
                "build with objdetect cascades (e.g. opencv-python-headless<5) or use RegionDetector",
                source=str(cascade_xml),
            )
        self.classifier = cv2.CascadeClassifier(cascade_xml)
        if self.classifier.empty():
            raise InputError("could not load the cascade classifier", source=str(cascade_xml))
        self.scale_factor = scale_factor
        self.min_neighbors = min_neighbors
        self.min_size = min_size

    def detect(self, rgb: np.ndarray, depth: np.ndarray | None = None) -> list[Detection]:
        cv2 = require("cv2", "vision")
        gray = cv2.cvtColor(np.asarray(rgb, np.uint8), cv2.COLOR_RGB2GRAY)
        boxes, _, weights = self.classifier.detectMultiScale3(
            gray, scaleFactor=self.scale_factor, minNeighbors=self.min_neighbors,
            minSize=self.min_size, outputRejectLevels=True,
        )
        return [
            Detection((int(b[0]), int(b[1]), int(b[2]), int(b[3])), float(s))
            for b, s in zip(np.reshape(boxes, (-1, 4)), np.ravel(weights), strict=True)
        ]


class RegionDetector:
    """:func:`vaplan.vision.detect` regions as detections, optionally only those recognised as
    ``target`` by a :class:`~vaplan.vision.recognise.HistogramRecogniser`."""

    def __init__(self, recogniser=None, target: str | None = None, options=None):
        self.recogniser = recogniser
        self.target = target
        self.options = options

    def detect(self, rgb: np.ndarray, depth: np.ndarray | None = None) -> list[Detection]:
        from vaplan.vision.pipeline import detect

        if depth is None:
            raise InputError("RegionDetector needs a depth image", source="depth")
        out = []
        for r in detect(rgb, depth, self.options):
            score = 1.0
            if self.recogniser is not None and self.target is not None:
                rec = self.recogniser.recognise(rgb, r.mask)
                if rec.name != self.target:
                    continue
                score = 1.0 - rec.distance
            x0, y0, x1, y1 = r.bbox
            out.append(Detection((x0, y0, x1 - x0 + 1, y1 - y0 + 1), score))
        return out


@dataclass(frozen=True)
class TrackState:
    """Tracker output for one frame: the box (or ``None``), how it was found, frames coasted."""

    box: tuple[int, int, int, int] | None
    source: str  # "detector", "template", "lost", "init"
    coasted: int

    @property
    def center(self) -> tuple[float, float] | None:
        if self.box is None:
            return None
        x, y, w, h = self.box
        return (x + w / 2.0, y + h / 2.0)


class SingleTargetTracker:
    """Track one target across frames by gated detection with a template-matching fallback.

    Parameters
    ----------
    detector : Detector
    gate : max distance (pixels) between the predicted centre and an accepted detection.
    max_coast : frames the template fallback may bridge before the target is lost.
    min_ncc : minimum normalised cross-correlation accepted from the template fallback.
    """

    def __init__(self, detector: Detector, *, gate: float = 60.0, max_coast: int = 10, min_ncc: float = 0.6):
        self.detector = detector
        self.gate = gate
        self.max_coast = max_coast
        self.min_ncc = min_ncc
        self.box: tuple[int, int, int, int] | None = None
        self.velocity = (0.0, 0.0)
        self.template: np.ndarray | None = None
        self.coasted = 0

    def init(self, rgb: np.ndarray, box: tuple[int, int, int, int]) -> TrackState:
        """Start tracking the target inside ``box`` = (x, y, w, h)."""
        x, y, w, h = (int(v) for v in box)
        if w <= 0 or h <= 0:
            reject(box, "box", "(x, y, w, h) with w, h > 0", source="box")
        self.box = (x, y, w, h)
        self.velocity = (0.0, 0.0)
        self.template = self._crop(rgb, self.box)
        self.coasted = 0
        return TrackState(self.box, "init", 0)

    @staticmethod
    def _crop(rgb, box):
        x, y, w, h = box
        H, W = rgb.shape[:2]
        x0, y0 = max(0, x), max(0, y)
        x1, y1 = min(W, x + w), min(H, y + h)
        return np.ascontiguousarray(rgb[y0:y1, x0:x1])

    def _accept(self, rgb, box, source):
        old = self.box
        if old is not None:
            (ox, oy), (nx, ny) = self._c(old), self._c(box)
            self.velocity = (nx - ox, ny - oy)
        self.box = tuple(int(v) for v in box)
        if source == "detector":
            self.template = self._crop(rgb, self.box)
            self.coasted = 0
        else:
            self.coasted += 1
        return TrackState(self.box, source, self.coasted)

    @staticmethod
    def _c(box):
        x, y, w, h = box
        return (x + w / 2.0, y + h / 2.0)

    def update(self, rgb: np.ndarray, depth: np.ndarray | None = None) -> TrackState:
        """Process one frame; returns where the target is now (or that it is lost)."""
        cv2 = require("cv2", "vision")
        if self.box is None:
            raise InputError("tracker not initialised; call init(rgb, box) first", source="tracker")
        px, py = self._c(self.box)
        px, py = px + self.velocity[0], py + self.velocity[1]
        dets = self.detector.detect(rgb, depth)
        best, best_d = None, math.inf
        for d in dets:
            cx, cy = d.center
            dist = math.hypot(cx - px, cy - py)
            if dist <= self.gate and dist < best_d:
                best, best_d = d, dist
        if best is not None:
            return self._accept(rgb, best.box, "detector")
        if self.template is not None and self.template.size and self.coasted < self.max_coast:
            x, y, w, h = self.box
            th, tw = self.template.shape[:2]
            H, W = rgb.shape[:2]
            m = int(self.gate)
            x0, y0 = max(0, int(px - tw / 2) - m), max(0, int(py - th / 2) - m)
            x1, y1 = min(W, int(px + tw / 2) + m), min(H, int(py + th / 2) + m)
            win = np.ascontiguousarray(rgb[y0:y1, x0:x1])
            if win.shape[0] >= th and win.shape[1] >= tw:
                res = cv2.matchTemplate(win, self.template, cv2.TM_CCOEFF_NORMED)
                _, score, _, loc = cv2.minMaxLoc(res)
                if score >= self.min_ncc:
                    return self._accept(rgb, (x0 + loc[0], y0 + loc[1], tw, th), "template")
        self.coasted = self.max_coast
        return TrackState(None, "lost", self.coasted)
