"""The disinfection robot's fast per-frame analysis gives the plain implementation's answers: the
shift-based morphology against scipy's, the grouped region analysis against a per-region loop,
the batched percentile bounds against numpy's, the shared-context renderer against
``mujoco.Renderer``; and P4's highlight bridging keeps a pull bar whole."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy import ndimage

from vaplan.sim.disinfection import door_perception as vis

pytestmark = pytest.mark.timeout(300)

_masks = hnp.arrays(bool, st.tuples(st.integers(3, 24), st.integers(3, 24)))


@settings(max_examples=80, deadline=None)
@given(_masks)
def test_shift_morphology_is_scipys(m):
    assert np.array_equal(vis._erode(m), ndimage.binary_erosion(m))
    assert np.array_equal(vis._dilate(m), ndimage.binary_dilation(m))
    assert np.array_equal(vis._dilate(vis._erode(m)), ndimage.binary_opening(m, iterations=1))
    assert np.array_equal(vis._dilate(vis._dilate(m)), ndimage.binary_dilation(m, iterations=2))


def _reference_candidates(depth, focal, plane, *, proud=(0.015, 0.15), min_area=12, limit=None):
    """The plain implementation: scipy's morphology, a pass per region over its bounding box."""
    h, w = depth.shape
    ok = np.isfinite(depth) & (depth > 0.05)
    rows, cols = np.mgrid[0:h, 0:w]
    z = np.where(ok, depth, np.nan).astype(np.float64)
    cx, cy = (w - 1) / 2, (h - 1) / 2
    X = (cols - cx) / focal * z
    Y = (cy - rows) / focal * z
    with np.errstate(invalid="ignore"):
        front = (plane.a * X + plane.b * Y + plane.c) - z
        mask = ok & (front > proud[0]) & (front < proud[1])
    top = int(h * 0.8)
    mask[top:, :] = False
    m = mask[:top + 3]
    opened = ndimage.binary_opening(m, iterations=1)
    mask[:top + 3] = opened | (m & ndimage.binary_dilation(opened, iterations=2))
    lab, n = ndimage.label(mask)
    if n == 0:
        return []
    sizes = ndimage.sum(mask, lab, index=np.arange(1, n + 1))
    edge = np.unique(np.concatenate([lab[0, :], lab[:, 0], lab[:, -1]]))
    sizes[edge[edge > 0] - 1] = 0
    out = []
    slices = ndimage.find_objects(lab)
    for k in np.argsort(-sizes, kind="stable"):
        if sizes[k] < min_area or (limit is not None and len(out) >= limit):
            break
        sl = slices[k]
        rr, cc = np.nonzero(lab[sl] == k + 1)
        rr, cc = rr + sl[0].start, cc + sl[1].start
        zz = z[rr, cc]
        pts = np.stack([(cc - cx) / focal * zz, (cy - rr) / focal * zz, zz], axis=1)
        out.append(vis.HandleDetection((float(cc.mean()), float(rr.mean())),
                                       (int(cc.min()), int(rr.min()), int(cc.max()), int(rr.max())), int(rr.size), pts))
    return out


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([None, 1, 3]), st.integers(2, 14))
def test_region_analysis_is_the_per_region_loops(seed, limit, blobs):
    rng = np.random.default_rng(seed)
    h, w = 60, 80
    depth = np.full((h, w), 1.0) + rng.normal(0, 0.002, (h, w))
    for _ in range(blobs):  # proud patches, some touching, some at the picture's edge
        r, c = rng.integers(0, h), rng.integers(0, w)
        depth[max(0, r - rng.integers(1, 6)):r + rng.integers(1, 6), max(0, c - rng.integers(1, 8)):c + rng.integers(1, 8)] \
            -= rng.uniform(0.02, 0.12)
    depth[rng.random((h, w)) < 0.05] = 0.0  # holes
    plane = vis.Plane(0.0, 0.0, 1.0, 1.0, 0.0, h * w)
    got = vis.handle_candidates(depth, 100.0, plane, min_area=4, limit=limit)
    want = _reference_candidates(depth, 100.0, plane, min_area=4, limit=limit)
    assert len(got) == len(want)
    for a, b in zip(got, want, strict=True):
        assert (a.centroid, a.box, a.area) == (b.centroid, b.box, b.area)
        assert np.array_equal(a.points, b.points)


@settings(max_examples=60, deadline=None)
@given(st.lists(hnp.arrays(np.float64, st.tuples(st.integers(1, 40), st.just(3)),
                           elements=st.floats(-2, 2, allow_nan=False)), min_size=1, max_size=8))
def test_batched_bounds_are_handle_bounds(point_sets):
    dets = [vis.HandleDetection((0.0, 0.0), (0, 0, 0, 0), len(p), p) for p in point_sets]
    cen, half = vis.regions_bounds(dets)
    for d, c, hf in zip(dets, cen, half, strict=True):
        c0, h0 = vis.handle_bounds(d)
        assert np.array_equal(c, c0) and np.array_equal(hf, h0)


def test_shared_context_renderer_draws_what_mujocos_does():
    mj = pytest.importorskip("mujoco")
    from vaplan.sim.disinfection.door_render import CameraRenderer
    from vaplan.sim.disinfection.door_world import DoorCell, generate_door_scene

    for seed in (1, 2):  # the second model reuses the first one's context
        c = DoorCell(generate_door_scene(seed=seed), seed=seed)
        c.model.vis.quality.offsamples = 0
        ref = mj.Renderer(c.model, c.height, c.width)
        mine = CameraRenderer(c.model, c.height, c.width)
        try:
            ref.update_scene(c.data, camera="rgbd")
            mine.update_scene(c.data, camera="rgbd")
            rgb, depth = mine.render_rgbd()
            assert np.array_equal(rgb, ref.render())
            ref.enable_depth_rendering()
            assert np.array_equal(depth, ref.render())
            ref.enable_segmentation_rendering()
            mine.enable_segmentation_rendering()
            assert np.array_equal(mine.render(), ref.render())
        finally:
            ref.close()
            mine.close()
            c.close()


def test_highlight_bridging_keeps_a_pull_bar_whole():
    """A brushed pull bar under a ceiling lamp: a clipped highlight runs down its middle with no
    depth, leaving strips a pixel or two wide that the region's opening erases; bridged over the
    highlight, P4's bounds are on the grip, unbridged they are on its lower end."""
    pytest.importorskip("mujoco")
    from vaplan.sim.disinfection import door_autonomous as auto
    from vaplan.sim.disinfection.door_judge import JUDGE
    from vaplan.sim.disinfection.door_state import TrialState
    from vaplan.sim.disinfection.door_world import DOOR_X, STANDOFF, DoorCell, generate_door_scene

    sc = generate_door_scene(seed=1004)
    assert sc.handle == "bar"
    probe = DoorCell(sc)
    gy = float(probe.handle_center()[1])
    probe.close()
    sc = replace(sc, start=(DOOR_X - STANDOFF, gy, 0.0))  # where a good P3 leaves the robot
    verdicts = {}
    for bridge in (False, True):
        c = DoorCell(sc, seed=4)
        s = TrialState("p4", c)
        before = auto.BOUNDS_BRIDGE
        auto.BOUNDS_BRIDGE = bridge
        try:
            v, _ = auto.auto_bounds(s, np.random.default_rng(0))
        finally:
            auto.BOUNDS_BRIDGE = before
        verdicts[bridge] = JUDGE.after(s, "P4") if v == "ok" else v
        c.close()
    assert verdicts[True] is None
    assert verdicts[False] == "kinematic bounds off the handle"
