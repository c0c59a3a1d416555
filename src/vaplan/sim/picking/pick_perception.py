"""The cell's camera as the robot and the operator receive it, and the robot's perception.

- :func:`camera_artefacts`: the wrist RGB-D camera's noise on a rendered frame (RGB noise, depth
  noise growing with the square of the distance, dropped depth readings), the same for the robot's
  pipeline and the operator's HUD;
- :func:`hud_frame`: the image a person at the console sees -- the wrist camera *with* the gripper's
  fingers in view, after :func:`camera_artefacts`;
- :class:`RobotPerception`: the autonomous modules' perception: :func:`vaplan.vision.detect`
  (the default method), the Ch. 2 :class:`~vaplan.vision.HistogramRecogniser`,
  :func:`~vaplan.vision.plane_distance`, target estimates in world coordinates (Fig. 4.15's
  constant camera-gripper transform) and tracking by re-detection near the predicted position.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from vaplan.sim.picking.pick_state import Estimate, TrialState
from vaplan.sim.picking.pick_world import Cell, generate_cell_scene

__all__ = ["camera_artefacts", "hud_frame", "HudFrame", "recogniser", "item_colours", "RobotPerception", "DEPTH_STD",
           "DROPOUT", "RGB_STD", "SATURATED", "DARK_LEVEL", "DARK_DROPOUT"]

#: Depth noise at 0.5 m (metres), RGB noise (grey levels), share of dropped depth readings.
DEPTH_STD, RGB_STD, DROPOUT = 0.0015, 2.0, 0.002
#: A pixel this bright in every channel is saturated (a specular highlight): the depth camera's
#: IR pattern is washed out there too, so it has no depth reading.
SATURATED = 245
#: Below this mean grey level a surface returns too little IR: its depth readings drop out with
#: probability :data:`DARK_DROPOUT` (active-stereo depth on dark plastic).
DARK_LEVEL, DARK_DROPOUT = 45, 0.6


@lru_cache(maxsize=8)
def _noise_bank(n: int) -> np.ndarray:
    """Standard normal noise, drawn once per size; frames take random windows of it (cheaper than
    fresh draws at every frame, and as random for the perception that sees it)."""
    return np.random.default_rng(12345).standard_normal(2 * n, dtype=np.float32)


def _noise(shape, rng) -> np.ndarray:
    n = int(np.prod(shape))
    bank = _noise_bank(n)
    k = int(rng.integers(0, n))
    return bank[k:k + n].reshape(shape)


def camera_artefacts(rgb: np.ndarray, depth: np.ndarray, rng) -> tuple[np.ndarray, np.ndarray]:
    """The wrist camera's artefacts on a rendered frame: ``(rgb, depth)``; an empty depth stays empty.

    RGB noise; depth noise growing with the square of the distance; dropped readings: a few
    everywhere (:data:`DROPOUT`), none where the colour image is saturated (:data:`SATURATED`,
    specular highlights) and many on dark surfaces (:data:`DARK_LEVEL`, :data:`DARK_DROPOUT`)."""
    out_rgb = np.clip(rgb + RGB_STD * _noise(rgb.shape, rng), 0, 255).astype(np.uint8)
    if depth.size == 0:
        return out_rgb, depth
    scale = (depth / np.float32(0.5)) ** 2
    d = depth + DEPTH_STD * scale * _noise(depth.shape, rng)
    u = rng.random(depth.shape, dtype=np.float32)
    drop = u < DROPOUT
    if rgb.shape[:2] == depth.shape:
        drop |= rgb.min(axis=2) >= SATURATED
        dark = rgb.sum(axis=2, dtype=np.int32) < 3 * DARK_LEVEL
        drop |= dark & (u < DARK_DROPOUT)
    d[drop] = 0.0
    return out_rgb, d.astype(np.float32)


@dataclass(frozen=True)
class HudFrame:
    """What the HUD shows: the camera image (fingers in view) and the distance readouts."""

    rgb: np.ndarray
    depth: np.ndarray
    time: float

    def readouts(self) -> dict[str, float | None]:
        """The HUD's distance readouts (metres; ``None`` without a reading): ``center`` (under the
        reticle), ``left`` and ``right`` (the image's outer sixths, in the upper quarter, clear of
        the fingers)."""
        d = self.depth
        if d.size == 0:
            return {"left": None, "center": None, "right": None}
        h, w = d.shape

        def med(rows, cols):
            v = d[rows, cols]
            v = v[np.isfinite(v) & (v > 0)]
            return float(np.median(v)) if v.size else None

        mid = slice(h // 2 - 4, h // 2 + 4)
        top = slice(h // 4 - 4, h // 4 + 4)
        return {"left": med(top, slice(0, w // 6)), "center": med(mid, slice(w // 2 - 4, w // 2 + 4)),
                "right": med(top, slice(w - w // 6, w))}


def hud_frame(cell: Cell, rng, *, depth: bool = True) -> HudFrame:
    """The frame a person at the console sees now: the wrist camera with the gripper in view,
    after the camera's artefacts. ``depth=False`` skips the depth pass (no readouts)."""
    f = cell.frame(segmentation=False, gripper=True, depth=depth)
    rgb, d = camera_artefacts(f.rgb, f.depth, rng)
    return HudFrame(rgb, d, f.time)


@lru_cache(maxsize=4)
def recogniser(width: int, height: int):
    """The Ch. 2 histogram recogniser trained on the four target items (rendered once per process
    from three reference layouts; the robot knows its four items, as the thesis' module did)."""
    from dataclasses import replace

    from vaplan.sim.picking.pick_world import REALISM
    from vaplan.vision import HistogramRecogniser
    from vaplan.vision.recognise import hs_histogram

    rec = HistogramRecogniser(bins=(16, 4), max_distance=0.6)
    # trained on the camera's own images (its noise included) under the ring light off and on;
    # 4 saturation bins, not the default 8: the items' saturations (about 200-230 of 255) straddle
    # the default's bin edge at 224, and the yellow item, at 217, matched only now and then
    hists: dict[str, list] = {}
    views = [(seed, ring) for ring in (0.0, REALISM.ring_light) for seed in (101, 102, 103)]
    for seed, ring in views:
        sc = replace(generate_cell_scene("uncluttered", seed=seed, n_clutter=0), ring_light=ring)
        cell = Cell(sc, width=width, height=height)
        f = cell.frame()
        rgb, _ = camera_artefacts(f.rgb, f.depth, np.random.default_rng(seed))
        for i in range(cell.scene.n_targets):
            mask = f.segmentation == i
            if mask.sum() >= 20:
                hists.setdefault(f"target{i}", []).append(hs_histogram(rgb, mask, bins=rec.bins))
        cell.close()
    rec.models.update({name: np.mean(hs, axis=0).astype(np.float32) for name, hs in hists.items()})
    return rec


@lru_cache(maxsize=4)
def item_colours(width: int, height: int) -> tuple[tuple[float, float], ...]:
    """What the four target items look like on the HUD: each one's median normalised chromaticity
    ``(r, g)`` in a reference view (the operator has seen the items before, as the robot's
    recogniser has)."""
    cell = Cell(generate_cell_scene("uncluttered", seed=101, n_clutter=0), width=width, height=height)
    f = cell.frame()
    out = []
    rgb = f.rgb.astype(np.float32)
    s = rgb.sum(axis=2) + 1e-3
    for i in range(cell.scene.n_targets):
        m = f.segmentation == i
        out.append((float(np.median(rgb[..., 0][m] / s[m])), float(np.median(rgb[..., 1][m] / s[m]))))
    cell.close()
    return tuple(out)


class RobotPerception:
    """The autonomous modules' eyes on one cell (see the module docstring)."""

    def __init__(self, width: int, height: int) -> None:
        self.width, self.height = width, height
        self.offset = (0, 0)

    def perceive(self, st: TrialState, rng, *, segmentation: bool = False, window=None):
        """One noisy RGB-D frame and the detected, recognised regions ``[(region, name)]``.

        ``window = (x0, y0, w, h)``: detect only in that part of the image (tracking: a window of
        half the image around the predicted target, 4x less perception work); region centroids
        and masks are then in window coordinates, :attr:`offset` says where the window is. The
        ground-truth segmentation (``segmentation=True``) is for the judge only."""
        from vaplan.vision import HeightOptions, detect

        f = st.cell.frame(segmentation=segmentation)
        rgb0, depth0 = f.rgb, f.depth
        x0 = y0 = 0
        opts = None
        if window is not None:
            x0, y0, w, h = window
            rgb0, depth0 = rgb0[y0:y0 + h, x0:x0 + w], depth0[y0:y0 + h, x0:x0 + w]
            opts = HeightOptions(max_area_fraction=0.6)
        rgb, depth = camera_artefacts(rgb0, depth0, rng)
        try:
            regions = detect(rgb, depth, options=opts)
        except Exception:  # noqa: BLE001 - a perception failure is "nothing seen"
            regions = []
        rec = recogniser(self.width, self.height)
        out = [(r, rec.recognise(rgb, r.mask).name) for r in regions]
        self.offset = (x0, y0)
        return f, depth, out

    @staticmethod
    def unproject(cell: Cell, col: float, row: float, zc: float) -> np.ndarray:
        """World (x, y) of an image point at camera depth ``zc`` (the robot's odometry + pinhole)."""
        x, y, _, r = cell.pose
        cx, cy = (cell.width - 1) / 2, (cell.height - 1) / 2
        u = (col - cx) * zc / cell.focal
        v = -(row - cy) * zc / cell.focal
        cr, sr = math.cos(r), math.sin(r)
        return np.array([x + cr * u - sr * v, y + sr * u + cr * v])

    def estimate_from(self, st: TrialState, region, name, depth, offset=(0, 0)) -> Estimate:
        """The world estimate of a detected region: position, top, work surface, grasp angle."""
        from vaplan.vision import plane_distance

        c = st.cell
        z = c.pose[2]
        zc = float(region.depth) if math.isfinite(region.depth) else z - 0.03
        try:
            table = z - float(plane_distance(depth))
        except Exception:  # noqa: BLE001
            table = 0.0
        ang = None
        if region.elongation >= 1.25 and math.isfinite(region.grasp_angle):
            ang = c.pose[3] - region.grasp_angle  # image angle -> world angle of the closing direction
        col, row = region.centroid[0] + offset[0], region.centroid[1] + offset[1]
        return Estimate(name, self.unproject(c, col, row, zc), z - zc, table, ang)

    def track(self, st: TrialState, rng) -> bool:
        """Re-detect the tracked target near its predicted image position; update the estimate."""
        est = st.estimate
        c = st.cell
        pu, pv, _ = c.project((est.xy[0], est.xy[1], est.top))
        w, h = c.width // 2, c.height // 2
        if math.isfinite(pu):
            x0 = int(min(max(pu - w / 2, 0), c.width - w))
            y0 = int(min(max(pv - h / 2, 0), c.height - h))
        else:
            x0, y0 = (c.width - w) // 2, (c.height - h) // 2
        f, depth, regions = self.perceive(st, rng, window=(x0, y0, w, h))
        pu, pv = pu - x0, pv - y0
        best, bd = None, 1e9
        for r, name in regions:
            if est.name is not None and name != est.name:
                continue
            d = math.hypot(r.centroid[0] - pu, r.centroid[1] - pv) if math.isfinite(pu) else 1e9
            if d < bd:
                best, bd = r, d
        if best is None or bd > 0.25 * c.width:
            est.misses += 1
            return est.misses < 3
        new = self.estimate_from(st, best, est.name, depth, (x0, y0))
        est.xy, est.top, est.table = new.xy, new.top, new.table
        if new.angle is not None or best.elongation < 1.25:
            est.angle = new.angle
        est.misses = 0
        return True

    def select_nearest(self, st: TrialState, rng, *, near=None, segmentation: bool = True):
        """The recognised target region nearest the image centre (or ``near``): the Ch. 6
        autonomous selection rule; with a specified item (``st.wanted``) only the regions
        recognised as that item count. Returns ``(region, name, frame, depth)`` or ``None``."""
        f, depth, regions = self.perceive(st, rng, segmentation=segmentation)
        c = st.cell
        px = near if near is not None else ((c.width - 1) / 2, (c.height - 1) / 2)
        want = None if st.wanted is None else f"target{st.wanted}"
        cands = [(r, n) for r, n in regions if n is not None and (want is None or n == want)]
        if not cands:
            return None
        r, n = min(cands, key=lambda rn: math.hypot(rn[0].centroid[0] - px[0], rn[0].centroid[1] - px[1]))
        return r, n, f, depth
