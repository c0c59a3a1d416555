"""Simulated human operators for the picking cell: joystick axis commands, a perception of the HUD
image of their own, reaction time, motor noise, learning.

Perception model ("human perception of the camera image", :class:`HumanEyes`). The operator sees
only what the HUD shows (section 4.1.18, Fig. 4.16): the wrist-camera image -- with the camera's
artefacts and the gripper's fingers in view (:func:`vaplan.sim.picking.pick_perception.hud_frame`), so
the fingers and other objects hide parts of it -- the reticle and yaw line, and the distance
readouts. No simulator state reaches them. They know what the four items look like (their
colours, as a person is told what to pick). At every *glance* (each ``glance`` seconds):

- **where**: the pixels of their target's colour (normalised chromaticity within
  :data:`COLOUR_TOLERANCE` of the remembered one), the connected blob nearest where they last saw
  it; its centroid + an error of standard deviation ``px_noise`` pixels that drifts from glance to
  glance (AR(1), correlation :data:`PERSISTENCE`). No such blob (out of view, hidden): no estimate;
- **which way**: the blob's principal axis (second moments); the short side's angle to the yaw
  line + a drifting error of standard deviation ``angle_noise``; a blob whose axes are within 25 % of each other looks round (any
  angle will do);
- **how far**: the HUD's readouts -- the table's distance (the larger of the left / right
  readouts), the centre distance (the target's top once centred) -- give the fingertips' height
  still to go, ``(table - finger length) - max(0.25 (table - centre), clearance)`` (they aim at a
  quarter of the object's height, never closer to the table than ``clearance``), with relative
  noise ``height_noise``.

Choosing a target: the blob of one of the four item colours nearest the image centre (distance
noise ``4 px_noise``); after a robot P1 that is the centred one.

Acting model. The operator pushes the joystick proportionally to the perceived error
(``aggressiveness`` = deflection per unit error, saturated at full deflection), with deflection
noise ``hand_noise`` (lowering to the grasp height they ease off to half deflection within 3 cm);
what they do is based on a glance ``latency`` seconds old (reaction time),
so a fast operator overshoots and corrects. Full deflection is :data:`JOY_SPEED` (linear) or
:data:`JOY_ROLL` (roll). The operator stops when the perceived error is within ``tolerance``
(pixels / degrees / mm), then takes one more look: if the error looks larger than
``recheck`` x the tolerance they re-attempt (a *soft error*, section 6.2: the module returns
``Retry``). Before each subtask they spend a decision time (lognormal, mean ``think``).

The operator's numbers and their learning across trials (Tables 6.1 -> 6.2) are the cells'
:class:`~vaplan.sim.OperatorModel`.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

import numpy as np

from vaplan.sim.operator_model import PERSISTENCE, OperatorModel

__all__ = ["make_cell_operators", "JOY_SPEED", "JOY_ROLL", "HumanEyes", "Sight", "Seen",
           "colour_blobs", "COLOUR_TOLERANCE"]

#: Linear speed at full joystick deflection, m/s.
JOY_SPEED = 0.10
#: Roll rate at full deflection, rad/s (30 deg/s).
JOY_ROLL = math.radians(30.0)


def make_cell_operators(m: int, *, seed: int = 0) -> list[OperatorModel]:
    """``m`` operators ``op1..opm`` with skills drawn from a fixed seed (uniform ranges: pixel noise
    2-5 px, angle noise 4-9 deg, height noise 10-25 %, latency 0.2-0.45 s, aggressiveness 0.7-1.4,
    tolerances 3-6 px / 4-8 deg / 3-6 mm, think time 0.8-1.8 s, novice factor 1.3-2.0, learning
    rate 0.3-1.0)."""
    rng = random.Random(f"cell-operators-{seed}")
    out = []
    for i in range(m):
        u = rng.uniform
        out.append(OperatorModel(
            f"op{i + 1}", px_noise=u(2.0, 5.0), angle_noise=math.radians(u(4.0, 9.0)),
            height_noise=u(0.10, 0.25), latency=u(0.2, 0.45), aggressiveness=u(0.7, 1.4),
            tolerance_px=u(3.0, 6.0), tolerance_angle=math.radians(u(4.0, 8.0)),
            tolerance_height=u(0.003, 0.006), think=u(0.8, 1.8), novice=u(1.3, 2.0),
            learning_rate=u(0.3, 1.0)))
    return out


#: Largest chromaticity difference (normalised r, g) at which a pixel looks like the target's colour.
COLOUR_TOLERANCE = 0.06


def _chroma(rgb) -> np.ndarray:
    c = np.asarray(rgb, np.float32)
    s = c[..., 0] + c[..., 1] + c[..., 2] + np.float32(1e-3)
    return np.stack([c[..., 0] / s, c[..., 1] / s], axis=-1)


def colour_blobs(rgb: np.ndarray, chroma, *, tolerance: float = COLOUR_TOLERANCE, min_area: int = 12,
                 image_chroma: np.ndarray | None = None):
    """Connected blobs of pixels that look like ``chroma`` (normalised ``(r, g)``): a list of
    ``(label image, label, area, (col, row))``, largest first (``labels == label`` is the blob).
    Dark pixels (mean < 25 grey levels) have no reliable colour and never match."""
    import cv2

    img = np.asarray(rgb)
    ch = _chroma(img) if image_chroma is None else image_chroma
    bright = (img[..., 0].astype(np.int16) + img[..., 1] + img[..., 2]) > 75
    near = (np.hypot(ch[..., 0] - chroma[0], ch[..., 1] - chroma[1]) < tolerance) & bright
    near = cv2.morphologyEx(near.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    n, lab, stats, cents = cv2.connectedComponentsWithStats(near, connectivity=8)
    out = [(lab, k, int(stats[k, cv2.CC_STAT_AREA]), (float(cents[k, 0]), float(cents[k, 1])))
           for k in range(1, n) if stats[k, cv2.CC_STAT_AREA] >= min_area]
    out.sort(key=lambda b: -b[2])
    return out


@dataclass
class Sight:
    """The operator's memory of their target: what it looks like and where they last saw it."""

    chroma: tuple[float, float]
    col: float
    row: float


@dataclass(frozen=True)
class Seen:
    """One glance at the target: perceived image position, the short side's angle to the yaw line
    (radians, the roll to turn; ``None``: looks round), the height still to go (metres; ``None``:
    no readout) and the blob (the pixels they took for the target)."""

    col: float
    row: float
    angle: float | None
    togo: float | None
    mask: np.ndarray


class HumanEyes:
    """A simulated operator's perception of the HUD image (module docstring)."""

    def __init__(self, op: OperatorModel, rng, item_colours, *, finger_length: float) -> None:
        self.op, self.rng = op, rng
        self.items = [tuple(c) for c in item_colours]  # normalised (r, g) of each item as seen before
        self.finger_length = finger_length
        self._err = np.zeros(3)  # the slowly drifting misjudgement: col, row (px), angle (rad)

    def _misjudge(self) -> np.ndarray:
        """This glance's perception error: AR(1) over glances (correlation :data:`PERSISTENCE`),
        stationary standard deviations ``px_noise`` and ``angle_noise``."""
        sd = np.array([self.op.px_noise, self.op.px_noise, self.op.angle_noise])
        rho = PERSISTENCE
        self._err = rho * self._err + math.sqrt(1 - rho * rho) * self.rng.normal(0.0, 1.0, 3) * sd
        return self._err

    def choose(self, hud, *, item: int | None = None) -> tuple[Sight, np.ndarray] | None:
        """The item blob nearest the image centre (of item ``item``'s colour only, when the operator
        was asked for that item): ``(sight, blob mask)`` or ``None``."""
        h, w = hud.rgb.shape[:2]
        best, bd = None, math.inf
        ch = _chroma(hud.rgb)
        for c in (self.items if item is None else [self.items[item]]):
            for lab, k, _, (col, row) in colour_blobs(hud.rgb, c, image_chroma=ch):
                d = math.hypot(col - (w - 1) / 2, row - (h - 1) / 2) + self.rng.normal(0.0, 4 * self.op.px_noise)
                if d < bd:
                    best, bd = (Sight(c, col, row), lab == k), d
        return best

    def look(self, hud, sight: Sight) -> Seen | None:
        """One glance at the target in ``hud``; updates where ``sight`` last saw it."""
        blobs = colour_blobs(hud.rgb, sight.chroma)
        if not blobs:
            return None
        lab, k, _, (col, row) = min(blobs, key=lambda b: math.hypot(b[3][0] - sight.col, b[3][1] - sight.row))
        mask = lab == k
        sight.col, sight.row = col, row
        n = self.rng.normal
        err = self._misjudge()
        ys, xs = np.nonzero(mask)
        cov = np.cov(np.c_[xs, ys].T.astype(np.float64)) if xs.size > 2 else np.eye(2)
        vals, vecs = np.linalg.eigh(cov)
        angle = None
        if vals[0] > 0 and math.sqrt(vals[1] / vals[0]) >= 1.25:
            major = math.atan2(vecs[1, 1], vecs[0, 1])
            a = -(major + math.pi / 2) + err[2]  # image y down -> roll sense
            angle = (a + math.pi / 2) % math.pi - math.pi / 2
        r = hud.readouts()
        togo = None
        sides = [v for v in (r["left"], r["right"]) if v is not None]
        if sides:
            table = max(sides)
            centre = r["center"] if r["center"] is not None else table
            aim = max(0.25 * max(0.0, table - centre), self.op.clearance)
            togo = ((table - self.finger_length) - aim) * (1.0 + n(0.0, self.op.height_noise))
        return Seen(col + err[0], row + err[1], angle, togo, mask)
