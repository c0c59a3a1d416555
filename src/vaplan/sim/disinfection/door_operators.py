"""Simulated operators of the disinfection cell: the average set (section 5.3) and the low performer
(Table 5.3).

The operator model is the cells' :class:`~vaplan.sim.OperatorModel` (
perception noise, reaction latency, joystick aggressiveness and noise, tolerances, decision time,
learning), read here as: ``px_noise`` for every image position they judge (the handle, the
nozzle, a marker), ``angle_noise`` for shapes and orientations, ``height_noise`` (relative) for
every distance readout of the HUD, ``tolerance_px`` / ``tolerance_height`` for when they stop.
What an operator decides from is only the HUD, and this module is how they see it: the handle as
the compact patch that stands out from the door around it (:func:`patches`, their own noise on
top: :func:`seen_handle`), the picture rendered only at a glance that needs it and reused while the
robot stands still (:func:`glance`), the left/centre/right distance readouts (:func:`hud_readouts`,
ray casts of the depth camera), and the system turning a click into a point (:func:`click_to_world`).
"""

from __future__ import annotations

import math
import random
from dataclasses import replace

import numpy as np

from vaplan.errors import InputError
from vaplan.sim.disinfection import door_perception as vis
from vaplan.sim.disinfection.door_motion import cam_to_world
from vaplan.sim.disinfection.door_state import TrialState
from vaplan.sim.disinfection.door_world import DoorFrame
from vaplan.sim.operator_model import PERSISTENCE, OperatorModel

__all__ = ["OPERATOR_SETS", "make_disinfection_operators", "low_performer", "think", "patches", "glance",
           "seen_handle", "readouts", "hud_readouts", "click_to_world", "STILL"]

OPERATOR_SETS = ("average", "low")


def make_disinfection_operators(m: int, *, seed: int = 0, operator_set: str = "average") -> list[OperatorModel]:
    """``m`` operators ``op1..opm``: skills drawn from a fixed seed (``average``), or ``m`` copies
    (learning apart, with their own draws) of the low performer (``low``)."""
    if operator_set not in OPERATOR_SETS:
        raise InputError(f"unknown operator set {operator_set!r}; expected average or low", place="--operator-set")
    rng = random.Random(f"door-operators-{seed}")
    out = []
    for i in range(m):
        u = rng.uniform
        op = OperatorModel(
            f"op{i + 1}", px_noise=u(2.0, 5.0), angle_noise=math.radians(u(4.0, 10.0)),
            height_noise=u(0.04, 0.10), latency=u(0.25, 0.45), aggressiveness=u(0.7, 1.3),
            hand_noise=u(0.08, 0.18), tolerance_px=u(3.0, 6.0), tolerance_angle=math.radians(u(1.5, 3.0)),
            tolerance_height=u(0.015, 0.03), think=u(1.5, 3.0), novice=u(1.3, 1.9), learning_rate=u(0.3, 0.9))
        out.append(low_performer(op) if operator_set == "low" else op)
    return out


def low_performer(op: OperatorModel) -> OperatorModel:
    """The Table 5.3 operator, read as error rates (``examples/disinfection_low_performer.yaml``):
    they fail more often at every manual module and are slower at most. Modelled as slower to
    decide and react (x2.5 think time, x1.7 latency), noisier eyes and hands, and sloppier: they
    stop at twice the average operator's tolerances and re-attempt only a gross error (``recheck``
    x1.5), so more of what they hand on is off and the judge sees it."""
    return replace(op, px_noise=op.px_noise * 1.6, angle_noise=op.angle_noise * 1.5, height_noise=op.height_noise * 1.5,
                   latency=op.latency * 1.7, hand_noise=op.hand_noise * 1.8, think=op.think * 2.5,
                   aggressiveness=op.aggressiveness * 0.7, novice=max(op.novice, 1.8),
                   tolerance_px=op.tolerance_px * 2.0, tolerance_height=op.tolerance_height * 2.0,
                   tolerance_angle=op.tolerance_angle * 2.0, recheck=op.recheck * 1.5)


def think(st: TrialState, op: OperatorModel, rng) -> float:
    """Decision time before acting (lognormal with mean ``op.think``), spent with the robot held."""
    return op.decision_time(rng, spread=0.5)

def patches(rgb: np.ndarray, near=None):
    """What a person sees: the handle is a compact patch that stands out from what surrounds it
    (local contrast, not a colour they were told), away from the picture's border; the nozzle is
    the blue patch. The handle is the largest such patch, or with ``near`` (an image point: where
    they saw it last) the one nearest that point. Returns (handle region mask, nozzle mask)."""
    from scipy import ndimage

    img = rgb.astype(np.float32)
    h, w, _ = img.shape
    local = ndimage.uniform_filter(img, size=(31, 31, 1), mode="nearest")
    d = img - local
    diff2 = np.einsum("ijk,ijk->ij", d, d)
    blue = (img[..., 2] > img[..., 0] + 40) & (img[..., 2] > img[..., 1] + 10)
    cand = diff2 > 28.0 * 28.0
    rr, cc = np.nonzero(blue)
    if len(rr):  # the nozzle and 3 px around it are not a handle (dilated within its box)
        r0, r1, c0, c1 = max(0, rr.min() - 3), min(h, rr.max() + 4), max(0, cc.min() - 3), min(w, cc.max() + 4)
        cand[r0:r1, c0:c1] &= ~ndimage.binary_dilation(blue[r0:r1, c0:c1], iterations=3)
    cand[int(h * 0.85):, :] = False
    lab, n = ndimage.label(cand)
    handle = None
    best = 0.0
    for k, sl in enumerate(ndimage.find_objects(lab), start=1):
        if sl is None:
            continue
        r0, r1, c0, c1 = sl[0].start, sl[0].stop, sl[1].start, sl[1].stop
        bh, bw = r1 - r0, c1 - c0
        if r0 <= 1 or c0 <= 1 or r1 >= h - 1 or c1 >= w - 1 or bh > 0.6 * h or bw > 0.6 * w:
            continue  # door edges, the floor line, the frame's border: not a handle
        mask = lab[sl] == k
        area = float(mask.sum())
        if area < 6 or max(bh, bw) > 20 * max(1, min(bh, bw)):  # a pull bar near is 13:1
            continue
        # a person knows where a handle is: at hand height, which in this camera (1.0 m up,
        # level) is the picture's middle band; a sign above or a closer at the top is not it
        pr_mid = (r0 + r1) / 2
        score = area * math.exp(-0.5 * ((pr_mid - h / 2) / (0.15 * h)) ** 2)
        if near is not None:
            pr, pc = np.nonzero(mask)
            score = -math.hypot(pc.mean() + c0 - near[0], pr.mean() + r0 - near[1])
        if handle is None or score > best:
            best, handle = score, lab == k
    return (np.zeros(cand.shape, bool) if handle is None else handle), blue

#: Joint motion (m, rad) below which the HUD picture is the one the operator saw last.
STILL = 1e-4

def glance(st: TrialState, *, rgb: bool = True, depth: bool = True) -> DoorFrame:
    """The HUD picture at the operator's glance: a new render only if the robot moved since the
    last one (its own joint readings; a still robot in a still room shows the same picture) or
    the last one lacks an image this glance needs. What the operator then judges is theirs."""
    c = st.cell
    q = np.array(c.data.qpos)
    f = st.hud
    if (f is not None and st.hud_pose is not None and (f.rgb is not None or not rgb)
            and (f.depth is not None or not depth) and float(np.max(np.abs(q - st.hud_pose))) < STILL):
        return f
    f = c.frame(rgb=rgb, depth=depth)
    st.hud, st.hud_pose = f, q
    return f

def seen_handle(st: TrialState, op: OperatorModel, rng, bias: np.ndarray | None = None, near=None):
    """The operator's glance: the handle's image centre and box as they judge them, or None.
    ``bias`` (4 pixels: the box's corners) is a misjudgement they keep from look to look; the rest
    of their error is fresh at each look (together ``px_noise``); ``near`` (an image point) is
    where they look for it (:func:`patches`)."""
    f = glance(st, depth=False)
    handle, _ = patches(f.rgb, near)
    if not handle.any():
        return f, None, None
    rr, cc = np.nonzero(handle)
    fresh = op.px_noise if bias is None else op.px_noise * math.sqrt(1 - PERSISTENCE**2)
    centre = np.array([cc.mean(), rr.mean()]) + rng.normal(0, fresh, 2)
    box = np.array([cc.min(), rr.min(), cc.max(), rr.max()], float) + rng.normal(0, fresh, 4)
    if bias is not None:
        centre, box = centre + (bias[:2] + bias[2:]) / 2, box + bias
    return f, centre, box

def readouts(st: TrialState) -> tuple[float, float, float]:
    """The HUD's left, centre and right distance readouts (:func:`perception.hud_distances`'s
    windows), sampled from the depth camera every 4th pixel without rendering a frame."""
    c = st.cell
    wins = vis.hud_window_pixels(c.height, c.width, stride=4)
    z = c.depth_at(np.concatenate([w[0] for w in wins]), np.concatenate([w[1] for w in wins]))
    out = []
    for part in np.split(z, np.cumsum([len(w[0]) for w in wins])[:-1]):
        ok = part > 0.05
        out.append(float(np.median(part[ok])) if ok.any() else math.nan)
    return out[0], out[1], out[2]

def hud_readouts(st: TrialState, op: OperatorModel, rng):
    left, centre, right = readouts(st)
    noisy = [v * (1 + rng.normal(0, op.height_noise * 0.3)) if math.isfinite(v) else math.nan
             for v in (left, centre, right)]
    return noisy

def click_to_world(st: TrialState, col: float, row: float) -> np.ndarray | None:
    """The system turns the operator's click into a point: the nearest valid depth in the 7 x 7
    pixels around it (the handle, not the door behind it)."""
    c = st.cell
    c0, r0 = int(round(col)), int(round(row))
    if not (0 <= c0 < c.width and 0 <= r0 < c.height):
        return None
    rr, cc = np.mgrid[max(0, r0 - 3):min(c.height, r0 + 4), max(0, c0 - 3):min(c.width, c0 + 4)]
    win = c.depth_at(cc.ravel(), rr.ravel())
    ok = np.isfinite(win) & (win > 0.05)
    if not ok.any():
        return None
    z = float(np.percentile(win[ok], 20))  # the near side (the handle), robust to the depth noise
    cx, cy = (c.width - 1) / 2, (c.height - 1) / 2
    return cam_to_world(c, [(col - cx) / c.focal * z, (cy - row) / c.focal * z, z])
