"""Bin-picking perception of thesis Ch. 4 (section 4.1.1-4.1.7) and the Ch. 2 recogniser.

Public entry points:

- :func:`detect` ``(rgb, depth, method="height") -> Detections`` (a list of :class:`Region`):
  ``"height"`` (default) = plane fit + height above it + colour watershed; ``"thesis"`` =
  Alg. 4.1-4.5 + fusion (section 4.1.4); both with the grasp angle of Eq. 4.3-4.9;
- :func:`plane_distance` ``(depth) -> PlaneDistance`` (a float with ``.tilt``; RANSAC plane fit,
  or section 4.1.1's depth histogram with ``method="histogram"``), :func:`fit_plane`;
- :func:`select_target`, :class:`HistogramRecogniser`, :class:`SingleTargetTracker`.

Needs the ``vision`` extra (OpenCV, scikit-image, SciPy). The rendered test scenes are simulation:
:mod:`vaplan.sim.scenes` (``sim`` extra, MuJoCo).
"""

from __future__ import annotations

from vaplan.vision.depth import PlaneDistance, plane_distance
from vaplan.vision.grasp import angle_difference, grasp_angle, wrap_half_pi
from vaplan.vision.pipeline import (
    METHODS,
    Detections,
    DetectOptions,
    HeightOptions,
    Region,
    detect,
    select_target,
)
from vaplan.vision.plane import PlaneFit, fit_plane, height_map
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
    "METHODS",
    "Detections",
    "plane_distance",
    "PlaneDistance",
    "fit_plane",
    "height_map",
    "PlaneFit",
    "select_target",
    "grasp_angle",
    "angle_difference",
    "wrap_half_pi",
    "Region",
    "DetectOptions",
    "HeightOptions",
    "HistogramRecogniser",
    "Recognition",
    "Detector",
    "Detection",
    "CascadeDetector",
    "RegionDetector",
    "SingleTargetTracker",
    "TrackState",
]
