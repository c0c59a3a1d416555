"""Histogram recogniser (Ch. 2) and single-target tracker (section 4.1.7)."""

from __future__ import annotations

import os

import cv2
import numpy as np
import pytest
from skimage import data

from support import require
from vaplan.errors import InputError
from vaplan.vision import (
    CascadeDetector,
    Detection,
    HistogramRecogniser,
    RegionDetector,
    SingleTargetTracker,
)


def patch(color, size=(30, 30), seed=0):
    rng = np.random.default_rng(seed)
    img = np.clip(np.array(color)[None, None] + rng.normal(0, 6, (*size, 3)), 0, 255)
    return img.astype(np.uint8)


def test_recogniser_names_known_colours_and_rejects_unknown():
    rec = HistogramRecogniser(max_distance=0.5)
    for name, c in (("red", (200, 20, 20)), ("green", (20, 180, 40)), ("blue", (20, 40, 200))):
        rec.add(name, patch(c))
    assert rec.recognise(patch((190, 30, 25), seed=3)).name == "red"
    assert rec.recognise(patch((25, 45, 210), seed=4)).name == "blue"
    r = rec.recognise(patch((220, 200, 20), seed=5))  # yellow: nothing close
    assert r.name is None and set(r.distances) == {"red", "green", "blue"}


def test_recogniser_uses_the_mask_only():
    img = patch((200, 20, 20))
    img[:, 15:] = patch((20, 40, 200), size=(30, 15))
    mask = np.zeros(img.shape[:2], bool)
    mask[:, 15:] = True
    rec = HistogramRecogniser().add("red", patch((200, 20, 20))).add("blue", patch((20, 40, 200)))
    assert rec.recognise(img, mask).name == "blue"
    with pytest.raises(InputError):
        rec.recognise(img, np.zeros_like(mask))
    with pytest.raises(InputError):
        HistogramRecogniser().recognise(img)


def test_cascade_detector_finds_the_astronauts_face():
    require(hasattr(cv2, "CascadeClassifier"),
            f"OpenCV's CascadeClassifier (this OpenCV {cv2.__version__} has none; opencv-python-headless<5 has)")
    xml = os.path.join(os.path.dirname(cv2.__file__), "data", "haarcascade_frontalface_default.xml")
    det = CascadeDetector(xml)
    found = det.detect(data.astronaut())
    assert found and all(isinstance(d, Detection) for d in found)
    cx, cy = max(found, key=lambda d: d.box[2]).center
    assert 150 < cx < 300 and 50 < cy < 200
    with pytest.raises(InputError):
        CascadeDetector("/nonexistent.xml")


def test_cascade_detector_on_an_opencv_without_cascades_is_one_clear_error(monkeypatch):
    monkeypatch.delattr(cv2, "CascadeClassifier", raising=False)  # as OpenCV 5 builds are
    with pytest.raises(InputError, match="no CascadeClassifier.*RegionDetector"):
        CascadeDetector("any.xml")


def _moving_box_frames(n=12):
    frames = []
    for k in range(n):
        rgb = np.full((240, 320, 3), 190, np.uint8)
        depth = np.full((240, 320), 0.6, np.float32)
        x, y = 60 + 12 * k, 80 + 5 * k
        rgb[y : y + 30, x : x + 50] = (200, 30, 30)
        rgb[y + 8 : y + 14, x + 10 : x + 30] = (120, 20, 20)  # texture for the template fallback
        depth[y : y + 30, x : x + 50] = 0.55
        # a distractor that does not move, different colour
        rgb[180:210, 20:60] = (30, 30, 200)
        depth[180:210, 20:60] = 0.55
        frames.append((rgb, depth, (x + 25, y + 15)))
    return frames


def test_tracker_follows_a_moving_box_through_detector_dropouts():
    rec = HistogramRecogniser().add("red", patch((200, 30, 30))).add("blue", patch((30, 30, 200)))
    inner = RegionDetector(rec, "red")

    class Flaky:  # a detector that misses every third frame, as a cascade does
        def __init__(self):
            self.k = 0

        def detect(self, rgb, depth=None):
            self.k += 1
            return [] if self.k % 3 == 0 else inner.detect(rgb, depth)

    frames = _moving_box_frames()
    tr = SingleTargetTracker(Flaky(), gate=40)
    tr.init(frames[0][0], (60, 80, 50, 30))
    sources = []
    for rgb, depth, (cx, cy) in frames[1:]:
        s = tr.update(rgb, depth)
        sources.append(s.source)
        assert s.center is not None
        assert abs(s.center[0] - cx) < 4 and abs(s.center[1] - cy) < 4
    assert "template" in sources and "detector" in sources


def test_tracker_reports_lost_and_needs_init():
    class Nothing:
        def detect(self, rgb, depth=None):
            return []

    tr = SingleTargetTracker(Nothing(), max_coast=2)
    with pytest.raises(InputError):
        tr.update(np.zeros((10, 10, 3), np.uint8))
    blank = np.zeros((100, 100, 3), np.uint8)
    img = blank.copy()
    img[40:60, 40:60] = 255
    img[45:50, 45:50] = 0
    tr.init(img, (40, 40, 20, 20))
    assert tr.update(blank).source == "lost"
