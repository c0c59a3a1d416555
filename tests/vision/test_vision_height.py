"""The default detector, stage by stage, on hand-made frames with known answers.

Frames are drawn with a pinhole model: a table plane (optionally tilted) and boxes standing on it,
so the plane, the heights, the masks and the grasp angles are known exactly.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from vaplan.errors import InputError
from vaplan.vision import (
    METHODS,
    Detections,
    DetectOptions,
    HeightOptions,
    angle_difference,
    detect,
    fit_plane,
    height_map,
    plane_distance,
)
from vaplan.vision.evaluate import iou
from vaplan.vision.height import color_edges, merge_similar, split_seeds

H, W = 240, 320
F = 0.5 * H / math.tan(math.radians(58.0) / 2)
BAD = (0.0, np.nan, np.inf, -np.inf, -0.5)


def table(distance: float = 0.6, tilt_deg: float = 0.0, axis_deg: float = 0.0) -> np.ndarray:
    """Depth of a plane ``distance`` away along the optical axis, tilted by ``tilt_deg``."""
    t, a = math.radians(tilt_deg), math.radians(axis_deg)
    n = np.array([math.sin(t) * math.cos(a), math.sin(t) * math.sin(a), math.cos(t)])
    d = distance * math.cos(t)  # perpendicular distance of a plane through (0, 0, distance)
    u = (np.arange(W) - (W - 1) / 2) / F
    v = (np.arange(H) - (H - 1) / 2) / F
    denom = n[0] * u[None, :] + n[1] * v[:, None] + n[2]
    return (d / denom).astype(np.float32)


def scene(boxes, *, distance=0.6, tilt_deg=0.0, colours=None):
    """RGB-D frame of axis-aligned image rectangles standing ``h`` above a flat table.

    ``boxes``: ``(x0, y0, x1, y1, h)`` image rectangles (inclusive) of box tops ``h`` metres high.
    Returns rgb, depth and the masks."""
    depth = table(distance, tilt_deg)
    rgb = np.full((H, W, 3), (190, 185, 175), np.uint8)
    palette = colours or [(200, 30, 30), (30, 150, 40), (30, 60, 210), (230, 180, 20), (150, 30, 170)]
    masks = []
    for k, (x0, y0, x1, y1, h) in enumerate(boxes):
        m = np.zeros((H, W), bool)
        m[y0:y1 + 1, x0:x1 + 1] = True
        depth[m] -= h
        rgb[m] = palette[k % len(palette)]
        masks.append(m)
    return rgb, depth, masks


def rotated_box(cx, cy, length, width, angle):
    """Mask of a rotated rectangle (image coordinates, ``angle`` of the long side)."""
    yy, xx = np.mgrid[0:H, 0:W]
    c, s = math.cos(angle), math.sin(angle)
    du, dv = (xx - cx) * c + (yy - cy) * s, -(xx - cx) * s + (yy - cy) * c
    return (np.abs(du) <= length / 2) & (np.abs(dv) <= width / 2)


# -- plane ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("tilt", [0.0, 2.0, 5.0, 10.0])
def test_fit_plane_recovers_distance_and_tilt(tilt):
    rgb, depth, _ = scene([(40, 40, 120, 100, 0.04), (200, 150, 260, 200, 0.02)], tilt_deg=tilt)
    p = fit_plane(depth)
    assert p.distance == pytest.approx(0.6, abs=1e-4)
    assert math.degrees(p.tilt) == pytest.approx(tilt, abs=0.05)
    assert p.normal_distance == pytest.approx(0.6 * math.cos(math.radians(tilt)), abs=1e-4)
    pd = plane_distance(depth)
    assert float(pd) == pytest.approx(0.6, abs=1e-4) and pd.method == "ransac"
    assert math.degrees(pd.tilt) == pytest.approx(tilt, abs=0.05)


def test_fit_plane_ignores_every_kind_of_invalid_reading():
    _, depth, _ = scene([(40, 40, 120, 100, 0.04)], tilt_deg=3.0)
    rng = np.random.default_rng(0)
    bad = rng.random(depth.shape) < 0.3
    depth[bad] = rng.choice(np.array(BAD, np.float32), size=int(bad.sum()))
    p = fit_plane(depth)
    assert p.distance == pytest.approx(0.6, abs=1e-4)
    assert math.degrees(p.tilt) == pytest.approx(3.0, abs=0.1)
    with pytest.raises(InputError, match="no valid depth"):
        fit_plane(np.full((10, 10), np.nan, np.float32))


def test_histogram_plane_distance_is_the_thesis_rule_and_misses_under_tilt():
    _, flat, _ = scene([(40, 40, 120, 100, 0.04)])
    assert float(plane_distance(flat, method="histogram")) == pytest.approx(0.6, abs=0.003)
    _, tilted, _ = scene([(40, 40, 120, 100, 0.04)], tilt_deg=10.0)
    # the tilted table spreads over many bins; the RANSAC fit keeps the centre's distance
    assert abs(float(plane_distance(tilted)) - 0.6) < abs(float(plane_distance(tilted, method="histogram")) - 0.6)
    with pytest.raises(InputError, match="unknown plane_distance method"):
        plane_distance(flat, method="mode")


def test_height_map_is_the_height_above_the_plane_and_nan_where_invalid():
    _, depth, masks = scene([(40, 40, 120, 100, 0.04)], tilt_deg=4.0)
    depth[0, 0] = np.nan
    depth[1, 1] = 0.0
    hm = height_map(depth, fit_plane(depth))
    assert np.isnan(hm[0, 0]) and np.isnan(hm[1, 1])
    table_px = ~masks[0]
    table_px[:2, :2] = False
    assert np.abs(hm[table_px]).max() < 1e-4
    # a box top 4 cm nearer along the ray stands about 4 cm high (cos of tilt and ray angle)
    assert np.median(hm[masks[0]]) == pytest.approx(0.04, abs=0.004)


# -- seeds, edges, merging --------------------------------------------------------------------------


def test_split_seeds_one_per_blob_unless_edges_cut_it_into_cores():
    raised = np.zeros((60, 80), bool)
    raised[10:50, 5:75] = True
    edges = np.zeros_like(raised)
    seeds, n = split_seeds(raised, edges, 50)
    assert n == 1 and (seeds[raised] == 1).all()
    edges[:, 40] = True  # a colour edge across the blob: two cores
    seeds, n = split_seeds(raised, edges, 50)
    assert n == 2 and set(np.unique(seeds[raised])) - {0} == {1, 2}
    small = edges.copy()
    small[:, 40] = False
    small[:, 70] = True  # cuts off a sliver smaller than min_core: still one seed
    assert split_seeds(raised, small, 200)[1] == 1


def test_colour_edges_ignore_shading_but_see_a_hue_change():
    rgb = np.zeros((40, 60, 3), np.uint8)
    rgb[:, :30] = (200, 40, 40)
    rgb[:, 30:] = (100, 20, 20)  # the same red in shadow
    assert not color_edges(rgb, 0.05).any()
    rgb[:, 30:] = (40, 160, 40)
    e = color_edges(rgb, 0.05)
    assert e[:, 28:32].any() and not e[:, :25].any()


def test_merge_similar_joins_touching_labels_of_one_colour_only():
    lab = np.zeros((20, 30), np.int32)
    lab[:, :10], lab[:, 10:20], lab[:, 20:] = 1, 2, 3
    rgb = np.zeros((20, 30, 3), np.uint8)
    rgb[:, :20] = (200, 40, 40)
    rgb[:, 20:] = (40, 40, 200)
    out, n = merge_similar(lab, 3, rgb, max_chroma=0.06)
    assert n == 2 and len(np.unique(out[:, :20])) == 1 and out[0, 0] != out[0, 25]


# -- detect -------------------------------------------------------------------------------------------


def test_detect_registry_lists_methods_and_says_which_ran():
    rgb, depth, _ = scene([(40, 40, 120, 100, 0.04)])
    assert set(METHODS) == {"height", "thesis"}
    for m in METHODS:
        got = detect(rgb, depth, m)
        assert isinstance(got, Detections) and got.method == m
    assert detect(rgb, depth).method == "height" and detect(rgb, depth).plane is not None
    assert detect(rgb, depth, DetectOptions()).method == "thesis"
    with pytest.raises(InputError, match="choose from 'height', 'thesis'"):
        detect(rgb, depth, "watershed")
    with pytest.raises(InputError, match="takes HeightOptions"):
        detect(rgb, depth, "height", options=DetectOptions())


@pytest.mark.parametrize("tilt", [0.0, 4.0])
def test_detect_finds_boxes_with_exact_masks_heights_and_angles(tilt):
    masks = [rotated_box(80, 70, 70, 30, math.radians(25)), rotated_box(220, 150, 60, 24, math.radians(-60)),
             rotated_box(90, 180, 40, 36, 0.0)]
    heights = [0.04, 0.015, 0.06]
    depth = table(0.55, tilt)
    rgb = np.full((H, W, 3), (190, 185, 175), np.uint8)
    for k, (m, h) in enumerate(zip(masks, heights, strict=True)):
        depth[m] -= h
        rgb[m] = [(200, 30, 30), (30, 150, 40), (30, 60, 210)][k]
    found = detect(rgb, depth)
    assert len(found) == 3
    for m, h, ang in zip(masks, heights, (25, -60, None), strict=True):
        r = max(found, key=lambda r: iou(r.mask, m))
        assert iou(r.mask, m) > 0.95
        assert r.height == pytest.approx(h, abs=0.003)
        if ang is not None:  # the grasp is along the short side: the long side + 90 degrees
            assert math.degrees(angle_difference(r.grasp_angle, math.radians(ang + 90))) < 2.0


def test_touching_boxes_of_equal_height_are_split_by_colour():
    rgb, depth, masks = scene([(60, 60, 139, 119, 0.03), (140, 60, 219, 119, 0.03)])
    found = detect(rgb, depth)
    assert len(found) == 2
    for m in masks:
        assert max(iou(r.mask, m) for r in found) > 0.95


def test_invalid_depth_on_an_object_is_recovered_by_colour_and_never_becomes_a_value():
    rgb, depth, masks = scene([(60, 60, 139, 119, 0.03)])
    depth[70:110, 70:100] = np.nan  # a dark patch without readings inside the object
    depth[60:119, 136:139] = 0.0  # the occlusion band at its edge
    depth[200:230, 20:60] = -np.inf  # a hole in the table
    found = detect(rgb, depth)
    assert len(found) == 1
    assert iou(found[0].mask, masks[0]) > 0.97
    assert not found[0].mask[200:230, 20:60].any()


def test_thin_rim_between_raised_and_table_goes_to_the_object():
    rgb, depth, masks = scene([(60, 60, 139, 119, 0.03)])
    # a sloping rim: the outermost 3 px stand only 1-3 mm high (below the seed threshold)
    ring = np.zeros((H, W), bool)
    ring[60:120, 60:140] = True
    ring[63:117, 63:137] = False
    depth[ring] = table()[ring] - 0.002
    found = detect(rgb, depth)
    assert iou(found[0].mask, masks[0]) > 0.97


def test_nothing_raised_means_nothing_detected():
    depth = table(0.5, 3.0)
    rgb = np.full((H, W, 3), 180, np.uint8)
    got = detect(rgb, depth)
    assert got == [] and got.method == "height" and got.plane.distance == pytest.approx(0.5, abs=1e-4)
    assert detect(rgb, (depth * 1000).astype(np.uint16)) == []  # integer millimetres


def test_detect_rejects_bad_images():
    rgb, depth, _ = scene([(40, 40, 120, 100, 0.04)])
    with pytest.raises(InputError):
        detect(rgb[:10], depth)
    with pytest.raises(InputError):
        detect(rgb.astype(np.float32), depth)
    with pytest.raises(InputError, match="no valid depth"):
        detect(rgb, np.zeros_like(depth))


_BASE = scene([(40, 40, 110, 90, 0.04), (150, 60, 200, 140, 0.02), (230, 150, 290, 200, 0.05)])
_FAR = ~ndimage.binary_dilation(np.any(_BASE[2], axis=0), iterations=6)  # >= 6 px from any object


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.001, 0.2), st.sampled_from(BAD))
def test_invalid_pixels_away_from_objects_do_not_change_detections(seed, fraction, value):
    rgb, depth, _ = _BASE
    ref = detect(rgb, depth)
    rng = np.random.default_rng(seed)
    sprinkled = depth.copy()
    sprinkled[_FAR & (rng.random(depth.shape) < fraction)] = value
    got = detect(rgb, sprinkled)
    assert len(got) == len(ref) == 3
    for r in ref:
        g = max(got, key=lambda g: iou(g.mask, r.mask))
        assert iou(g.mask, r.mask) == 1.0
        assert g.grasp_angle == pytest.approx(r.grasp_angle, abs=1e-9)


def test_height_options_scale_with_the_image():
    """``min_area`` counts pixels at 640 x 480: the same box at 320 x 240 (169 px) and at 640 x 480
    (every pixel doubled, 676 px) is kept and dropped at the same option values."""
    rgb, depth, _ = scene([(40, 40, 52, 52, 0.03)])

    def doubled(a):
        return np.repeat(np.repeat(a, 2, axis=0), 2, axis=1)

    for r, d, area in ((rgb, depth, 169), (doubled(rgb), doubled(depth), 676)):
        (region,) = detect(r, d)
        assert region.mask.sum() == area
        assert len(detect(r, d, options=HeightOptions(min_area=600))) == 1  # 150 px at 320 x 240
        assert detect(r, d, options=HeightOptions(min_area=720)) == []  # 180 px at 320 x 240
