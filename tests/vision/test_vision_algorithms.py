"""Hand-made images with known answers for each Ch. 4 perception stage."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from vaplan.errors import InputError
from vaplan.vision import (
    angle_difference,
    detect,
    grasp_angle,
    plane_distance,
    select_target,
    wrap_half_pi,
)
from vaplan.vision.color import color_segmentation, histogram_thresholds, localized_gamma
from vaplan.vision.depth import depth_segmentation
from vaplan.vision.fusion import UnionFind, fuse, neighbourhood
from vaplan.vision.grasp import (
    box_from_contacts,
    contact_points,
    convex_hull,
    grasp_from_box,
    min_area_box,
)


def rect_corners(cx, cy, w, h, a):
    u = np.array([math.cos(a), math.sin(a)])
    v = np.array([-u[1], u[0]])
    c = np.array([cx, cy])
    return np.array([c - u * w / 2 - v * h / 2, c + u * w / 2 - v * h / 2, c + u * w / 2 + v * h / 2, c - u * w / 2 + v * h / 2])


def scene_with_box(angle, *, w=140, h=50, size=(480, 640), color=(200, 30, 30), top=0.55, plane=0.60):
    H, W = size
    rgb = np.full((H, W, 3), 190, np.uint8)
    depth = np.full((H, W), plane, np.float32)
    mask = np.zeros((H, W), np.uint8)
    pts = rect_corners(W / 2 + 20, H / 2 - 10, w, h, angle).astype(np.int32)
    cv2.fillPoly(mask, [pts], 1)
    m = mask.astype(bool)
    rgb[m] = color
    depth[m] = top
    return rgb, depth, m


# --- Alg. 4.1 ---------------------------------------------------------------------------------
def test_localized_gamma_constant_image_is_x_to_one_minus_x():
    for v in (0.1, 0.5, 0.9):
        img = np.full((20, 20, 3), v, np.float32)
        out = localized_gamma(img)
        np.testing.assert_allclose(out, v ** (1 - v), rtol=1e-4)


def _box_blur(a: np.ndarray, k: int) -> np.ndarray:
    """A k x k mean, the border mirrored without repeating the edge pixel (cv2.blur's default)."""
    r = k // 2
    p = np.pad(a, r, mode="reflect")
    return sum(p[i : i + a.shape[0], j : j + a.shape[1]] for i in range(k) for j in range(k)) / (k * k)


def test_localized_gamma_brightens_dark_pixels_in_bright_surroundings():
    """Against a plain Alg. 4.1: three 5 x 5 blurs of the grey image give each pixel its exponent
    1 - C_blur. The dark patch in bright surroundings is lifted well above the x ** (1 - x) an
    unblurred exponent would give it."""
    img = np.full((40, 40, 3), 0.9, np.float32)
    img[18:22, 18:22] = 0.2
    blur = img[..., 0].astype(np.float64)
    for _ in range(3):
        blur = _box_blur(blur, 5)
    want = img[..., 0] ** (1.0 - blur)
    out = localized_gamma(img)
    for c in range(3):
        np.testing.assert_allclose(out[..., c], want, rtol=1e-4, atol=1e-6)
    assert out[20, 20, 0] > 0.2 ** (1 - 0.2) + 0.1 and out[0, 0, 0] >= 0.9 - 1e-6


# --- Alg. 4.2 ---------------------------------------------------------------------------------
@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(0, 255), min_size=4, max_size=300))
def test_histogram_thresholds_are_medians_of_the_two_halves(values):
    arr = np.array(values, np.uint8).reshape(1, -1)
    low, high = histogram_thresholds(arr.astype(np.float32) / 255.0)
    v = arr.ravel()
    cut = math.floor(v.mean())
    lo_part = np.sort(v[v <= cut])
    hi_part = np.sort(v[v > cut])
    ref_low = lo_part[max(0, math.ceil(len(lo_part) / 2) - 1)]
    assert low == ref_low
    if len(hi_part):
        ref_high = hi_part[max(0, math.ceil(len(hi_part) / 2) - 1)]
        assert high == max(low, ref_high)
    assert low <= high


# --- Alg. 4.3 / 4.4 ---------------------------------------------------------------------------
def test_color_segmentation_outlines_a_coloured_square():
    rgb = np.full((100, 100, 3), 180, np.uint8)
    rgb[30:70, 30:70] = (20, 40, 200)
    seg = color_segmentation(rgb)
    # the boundary is found, the interior and far background are not edges
    assert seg.edges[30:70, 28:33].any() and seg.edges[30:70, 67:72].any()
    assert not seg.edges[45:55, 45:55].any() and not seg.edges[0:10, 0:10].any()
    inside, outside = seg.labels[50, 50], seg.labels[5, 5]
    assert inside > 0 and outside > 0 and inside != outside
    assert seg.stage1.shape == seg.stage2.shape == rgb.shape[:2]


# --- Alg. 4.5 and plane distance --------------------------------------------------------------
def test_depth_segmentation_separates_a_raised_block():
    d = np.full((120, 160), 0.6, np.float32)
    d[40:80, 50:110] = 0.55
    seg = depth_segmentation(d)
    assert seg.labels[60, 80] > 0 and seg.labels[5, 5] > 0
    assert seg.labels[60, 80] != seg.labels[5, 5]


def test_plane_distance_nearest_major_peak_and_no_readings():
    rng = np.random.default_rng(0)
    d = (0.6 + rng.normal(0, 0.0015, (240, 320))).astype(np.float32)
    d[50:90, 60:120] = 0.52  # an object top: nearer, but a minor peak
    d[:, 300:] = 1.3  # floor beyond the table edge: farther
    d[0, :20] = np.nan
    d[1, :20] = 0.0
    d[2, :3] = 0.1  # flying pixels
    assert plane_distance(d) == pytest.approx(0.6, abs=0.002)
    # a nearer major surface wins (nearest peak)
    d2 = np.full((10, 10), 1.0, np.float32)
    d2[:, :5] = 0.8
    assert plane_distance(d2) == pytest.approx(0.8, abs=1e-6)
    with pytest.raises(InputError):
        plane_distance(np.full((5, 5), np.nan, np.float32))
    mm = np.full((20, 20), 600, np.uint16)
    mm[:4] = 0
    assert plane_distance(mm) == pytest.approx(600.0)


# --- fusion (section 4.1.4) -------------------------------------------------------------------
@settings(max_examples=30, deadline=None)
@given(st.integers(2, 30), st.lists(st.tuples(st.integers(0, 29), st.integers(0, 29)), max_size=40))
def test_union_find_matches_naive_components(n, edges):
    edges = [(a % n, b % n) for a, b in edges]
    uf = UnionFind(n)
    for a, b in edges:
        uf.union(a, b)
    comp = list(range(n))  # naive relabelling to a fixed point
    changed = True
    while changed:
        changed = False
        for a, b in edges:
            m = min(comp[a], comp[b])
            if comp[a] != m or comp[b] != m:
                comp[a] = comp[b] = m
                changed = True
    roots = uf.roots()
    for i in range(n):
        for j in range(n):
            assert (roots[i] == roots[j]) == (comp[i] == comp[j])


def test_neighbourhood_scales_by_one_plus_area_fraction():
    nb = neighbourhood(np.array([10, 10, 19, 29]), 100 * 100, margin=0.0)
    s = 1 + 10 * 20 / 10000
    np.testing.assert_allclose(nb, [14.5 - 5 * s, 19.5 - 10 * s, 14.5 + 5 * s, 19.5 + 10 * s])


def test_fuse_joins_same_depth_mode_and_keeps_different_apart():
    colour = np.zeros((20, 30), np.int32)
    colour[:, :9] = 1
    colour[:, 10:19] = 2  # column 9 is a colour edge
    colour[:, 20:] = 3  # column 19 too
    depth = np.ones((20, 30), np.int32)
    depth[:, 20:] = 2  # patch 3 lies on another depth surface
    labels, m = fuse(colour, 3, depth, fill_gap=0)
    assert m == 2
    assert labels[5, 2] == labels[5, 12] != labels[5, 25]


# --- grasp (Eq. 4.3-4.9) ----------------------------------------------------------------------
@settings(max_examples=80, deadline=None)
@given(
    st.floats(20, 200), st.floats(20, 200), st.floats(-math.pi, math.pi), st.floats(-50, 50), st.floats(-50, 50)
)
def test_box_from_contacts_recovers_box_rotation_and_short_side(w, h, a, cx, cy):
    c = rect_corners(cx, cy, w, h, a)
    bw, bh, theta = box_from_contacts(c)
    assert sorted((bw, bh)) == pytest.approx(sorted((w, h)), rel=1e-6, abs=1e-6)
    folded = abs(wrap_half_pi(a))
    assert theta == pytest.approx(min(folded, math.pi / 2 - folded), abs=1e-5)
    short = a if w <= h else a + math.pi / 2
    if abs(w - h) > 1e-3 * max(w, h):
        assert angle_difference(grasp_from_box(c), short) < 1e-5
    assert -math.pi / 2 < grasp_from_box(c) <= math.pi / 2


def test_contact_points_of_axis_aligned_box_run_around_it():
    cp = contact_points(np.array([[0, 0], [10, 0], [10, 4], [0, 4]], float))
    assert cp == {"left": (0.0, 4.0), "bottom": (10.0, 4.0), "right": (10.0, 0.0), "top": (0.0, 0.0)}
    assert grasp_from_box(np.array([[0, 0], [10, 0], [10, 4], [0, 4]], float)) == pytest.approx(math.pi / 2)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(0, 100), st.floats(0, 100)), min_size=3, max_size=60))
def test_min_area_box_matches_cv2_minarearect(points):
    p = np.array(points, np.float64)
    assume(len(convex_hull(p)) >= 3)  # collinear points: no area to compare with cv2
    box = min_area_box(p)
    (_, _), (cw, ch), _ = cv2.minAreaRect(p.astype(np.float32))
    assert box.w * box.h == pytest.approx(cw * ch, rel=1e-3, abs=1e-2)
    # every point is inside the box
    u = np.array([math.cos(box.angle), math.sin(box.angle)])
    v = np.array([-u[1], u[0]])
    rel = p - np.array(box.center)
    assert np.all(np.abs(rel @ u) <= box.w / 2 + 1e-6) and np.all(np.abs(rel @ v) <= box.h / 2 + 1e-6)


@pytest.mark.parametrize("deg", [0, 17, 30, 45, 60, 89, 90, 120, -35])
def test_grasp_angle_of_rasterised_rectangle(deg):
    _, _, mask = scene_with_box(math.radians(deg))
    short = math.radians(deg) + math.pi / 2  # box long side along deg
    est = grasp_angle(mask)
    assert math.degrees(angle_difference(est, short)) < 2.0
    ys, xs = np.nonzero(mask)
    (_, _), (w, h), a = cv2.minAreaRect(np.c_[xs, ys].astype(np.float32))
    cv_short = math.radians(a) if w <= h else math.radians(a) + math.pi / 2
    assert math.degrees(angle_difference(est, cv_short)) < 2.0


@given(st.floats(-100, 100))
def test_wrap_half_pi_range(a):
    w = wrap_half_pi(a)
    assert -math.pi / 2 < w <= math.pi / 2
    assert abs(math.sin(w - a)) < 1e-6


# --- detect / select_target -------------------------------------------------------------------
@pytest.mark.parametrize("deg", [0, 25, 70, -40])
def test_detect_finds_one_box_with_known_properties(deg):
    rgb, depth, m = scene_with_box(math.radians(deg))
    regions = detect(rgb, depth)
    assert len(regions) == 1
    r = regions[0]
    assert r.mask.shape == m.shape and r.mask.dtype == bool
    iou = (r.mask & m).sum() / (r.mask | m).sum()
    assert iou > 0.9
    ys, xs = np.nonzero(m)
    assert r.centroid == pytest.approx((xs.mean(), ys.mean()), abs=2.0)
    assert r.area == pytest.approx(m.sum(), rel=0.1)
    assert math.degrees(angle_difference(r.grasp_angle, math.radians(deg) + math.pi / 2)) < 3.0
    assert -math.pi / 2 < r.grasp_angle <= math.pi / 2
    assert r.height == pytest.approx(0.05, abs=0.005)


def test_detect_ignores_flat_prints_and_handles_missing_depth():
    rgb, depth, _ = scene_with_box(0.3)
    rgb[20:60, 20:80] = (30, 160, 40)  # a printed label on the table: colour, no height
    depth[100:105, :] = np.nan
    depth[200:203, :] = 0.0
    regions = detect(rgb, depth)
    assert len(regions) == 1
    assert plane_distance(depth) == pytest.approx(0.6, abs=1e-3)


def test_select_target_nearest_centre():
    rgb = np.full((200, 300, 3), 190, np.uint8)
    depth = np.full((200, 300), 0.6, np.float32)
    for (x, y), col in (((40, 40), (200, 0, 0)), ((160, 110), (0, 0, 200))):
        rgb[y - 15 : y + 15, x - 25 : x + 25] = col
        depth[y - 15 : y + 15, x - 25 : x + 25] = 0.55
    regions = detect(rgb, depth)
    assert len(regions) == 2
    t = select_target(regions, rgb.shape)
    assert t.centroid == pytest.approx((159.5, 109.5), abs=1.5)
    assert select_target([], rgb.shape) is None


def test_detect_bad_input():
    rgb = np.zeros((10, 10, 3), np.uint8)
    with pytest.raises(InputError):
        detect(rgb, np.zeros((10, 11), np.float32))
    with pytest.raises(InputError):
        detect(rgb.astype(np.float32), np.ones((10, 10), np.float32))
    with pytest.raises(InputError):
        detect(rgb[..., 0], np.ones((10, 10), np.float32))
