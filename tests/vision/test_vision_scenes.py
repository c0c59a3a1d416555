"""Rendered MuJoCo scenes: the generator's ground truth and the detector's accuracy on them."""

from __future__ import annotations

import math
import time

import cv2
import numpy as np
import pytest

from support import require_module
from vaplan.vision.scenes import add_sensor_noise, generate_scene, render  # sets MUJOCO_GL first

require_module("mujoco")

from vaplan.errors import InputError  # noqa: E402
from vaplan.vision import angle_difference, detect, plane_distance  # noqa: E402
from vaplan.vision.evaluate import score_frame  # noqa: E402


@pytest.fixture(scope="module")
def frames():
    return {
        cl: [render(generate_scene(6, cluttered=cl, seed=s)) for s in (1, 2)] for cl in (False, True)
    }


def test_render_ground_truth_is_consistent(frames):
    f = frames[False][0]
    assert f.rgb.shape == (480, 640, 3) and f.rgb.dtype == np.uint8
    assert f.depth.dtype == np.float32
    table = f.segmentation == -1
    np.testing.assert_allclose(f.depth[table], 0.6, atol=1e-4)  # along the optical axis
    assert set(np.unique(f.segmentation)) == {-1, *range(6)}
    for i, m in enumerate(f.object_masks):
        ys, xs = np.nonzero(m)
        # projected object centre lands on its pixels' centroid (top view, uncluttered)
        assert math.hypot(xs.mean() - f.centroids_px[i][0], ys.mean() - f.centroids_px[i][1]) < 4
        a = f.grasp_angles[i]
        if a is not None:
            (_, _), (w, h), ang = cv2.minAreaRect(np.c_[xs, ys].astype(np.float32))
            cv_short = math.radians(ang) if w <= h else math.radians(ang) + math.pi / 2
            assert math.degrees(angle_difference(a, cv_short)) < 4
        assert np.median(f.depth[m]) < 0.6 - 0.01


def test_cluttered_scenes_touch_or_overlap(frames):
    # in clutter some object is partly hidden or touches another one
    f = frames[True][0]
    kernel = np.ones((5, 5), np.uint8)
    touching = any(
        (cv2.dilate(a.astype(np.uint8), kernel) & b).any()
        for i, a in enumerate(f.object_masks)
        for b in f.object_masks[i + 1 :]
    )
    assert touching


def test_generate_scene_rejects_bad_counts():
    with pytest.raises(InputError):
        generate_scene(0)
    with pytest.raises(InputError):
        generate_scene(3, shapes=("sphere",))


def test_detect_on_uncluttered_scenes(frames):
    rates, errs = [], []
    for f in frames[False]:
        rgb, depth = add_sensor_noise(f, seed=0)
        t = time.perf_counter()
        regions = detect(rgb, depth)
        assert time.perf_counter() - t < 1.0  # loose here; the benchmark measures it
        s = score_frame(regions, f.object_masks, f.grasp_angles)
        rates.append(s.detection_rate)
        errs += [o.angle_error_deg for o in s.objects if o.angle_error_deg is not None]
        assert s.false_positives <= 1
        assert abs(plane_distance(depth) - f.plane_distance) < 0.005
    assert np.mean(rates) >= 0.6
    assert np.median(errs) < 3.0


def test_clutter_hurts_but_detect_still_finds_objects(frames):
    rates = []
    for f in frames[True]:
        s = score_frame(detect(f.rgb, f.depth), f.object_masks, f.grasp_angles)
        rates.append(s.detection_rate)
    assert np.mean(rates) >= 0.3
