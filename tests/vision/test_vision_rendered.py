"""Rendered MuJoCo scenes: the generator's ground truth and the detector's accuracy on them."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from support import require_module
from vaplan.sim.scenes import add_sensor_noise, generate_scene, render  # sets MUJOCO_GL first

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
        regions = detect(rgb, depth)  # its speed is a `make bench` row (bench_vision)
        s = score_frame(regions, f.object_masks, f.grasp_angles)
        rates.append(s.detection_rate)
        errs += [o.angle_error_deg for o in s.objects if o.angle_error_deg is not None]
        assert s.false_positives <= 1
        assert abs(plane_distance(depth) - f.plane_distance) < 0.005
    assert np.mean(rates) >= 0.9
    assert np.median(errs) < 3.0


def test_clutter_hurts_but_detect_still_finds_objects(frames):
    rates = []
    for f in frames[True]:
        s = score_frame(detect(f.rgb, f.depth), f.object_masks, f.grasp_angles)
        rates.append(s.detection_rate)
    assert np.mean(rates) >= 0.7


@pytest.fixture(scope="module")
def hard_frames():
    """The benchmark's conditions at a small size: random camera height and tilt, both tables."""
    return [render(generate_scene(n, cluttered=cl, seed=s, camera_height=None, tilt_deg=None, table=tab),
                   width=320, height=240)
            for n, cl, s, tab in ((5, False, 31, "textured"), (7, True, 32, "plain"), (4, True, 33, "textured"))]


def test_hard_scenes_ground_truth_camera_and_artefacts(hard_frames):
    for f in hard_frames:
        sc = f.scene
        assert 0.4 <= sc.camera_height <= 0.7 and 0.0 <= math.degrees(sc.tilt) <= 5.0
        table = f.segmentation == -1
        # the table's depth along the axis: the plane distance at the centre, tilt spreading it
        c = f.depth[f.depth.shape[0] // 2 - 2:f.depth.shape[0] // 2 + 3, f.depth.shape[1] // 2 - 2:f.depth.shape[1] // 2 + 3]
        if table[f.depth.shape[0] // 2, f.depth.shape[1] // 2]:
            assert np.median(c) == pytest.approx(f.plane_distance, abs=0.003)
        for level, frac in (("low", 0.01), ("high", 0.08)):
            rgb, depth = add_sensor_noise(f, invalid=level, seed=1)
            bad = ~(np.isfinite(depth) & (depth > 0))
            assert bad.mean() == pytest.approx(frac, rel=0.15)
            kinds = {"zero": (depth == 0).any(), "nan": np.isnan(depth).any(), "inf": np.isinf(depth).any(),
                     "neg": (depth < 0).any()}
            assert all(kinds.values()), kinds
    with pytest.raises(InputError, match="unknown artefact level"):
        add_sensor_noise(hard_frames[0], invalid="extreme")


def test_both_methods_on_hard_scenes_default_beats_thesis(hard_frames):
    res = {}
    for method in ("height", "thesis"):
        rates, errs, planes = [], [], []
        for i, f in enumerate(hard_frames):
            rgb, depth = add_sensor_noise(f, invalid="medium", seed=i)
            got = detect(rgb, depth, method)
            assert got.method == method
            s = score_frame(got, f.object_masks, f.grasp_angles, min_visible=60)
            rates.append(s.detection_rate)
            errs += [o.angle_error_deg for o in s.objects if o.angle_error_deg is not None]
            planes.append(abs(float(plane_distance(depth)) - f.plane_distance))
        res[method] = float(np.mean(rates))
        assert max(planes) < 0.005
        if method == "height":
            assert np.median(errs) < 3.0
    assert res["height"] >= 0.8
    assert res["height"] > res["thesis"]
