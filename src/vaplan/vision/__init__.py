"""Bin-picking perception of thesis Ch. 4 (section 4.1.1-4.1.7) and the Ch. 2 recogniser.

Public entry points:

- :func:`detect` ``(rgb, depth) -> list[Region]`` (Alg. 4.1-4.5, section 4.1.4, Eq. 4.3-4.9);
- :func:`plane_distance` ``(depth) -> float`` (section 4.1.1, depth histogram, 0.5 cm bins);
- :func:`select_target`, :class:`HistogramRecogniser`, :class:`SingleTargetTracker`.

Needs the ``vision`` extra (OpenCV, scikit-image, SciPy); scene rendering in
:mod:`vaplan.vision.scenes` needs the ``sim`` extra (MuJoCo).
"""

from __future__ import annotations

from vaplan.vision.depth import plane_distance
from vaplan.vision.grasp import angle_difference, grasp_angle, wrap_half_pi
from vaplan.vision.pipeline import DetectOptions, Region, detect, select_target
from vaplan.vision.recognise import HistogramRecogniser, Recognition
from vaplan.vision.track import (
    CascadeDetector,
    Detection,
    Detector,
    RegionDetector,
    SingleTargetTracker,
    TrackState,
)

__all__ = [
    "detect",
    "plane_distance",
    "select_target",
    "grasp_angle",
    "angle_difference",
    "wrap_half_pi",
    "Region",
    "DetectOptions",
    "HistogramRecogniser",
    "Recognition",
    "Detector",
    "Detection",
    "CascadeDetector",
    "RegionDetector",
    "SingleTargetTracker",
    "TrackState",
]
