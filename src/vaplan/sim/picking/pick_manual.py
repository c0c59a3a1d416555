"""The manual modules P1-P5: a simulated operator on the joystick, looking at the HUD image.

The operator (:class:`~vaplan.sim.picking.pick_operators.OperatorModel`) acts through the same
:meth:`Cell.command` interface a live operator uses and sees only :func:`hud_frame` -- the wrist
camera with the fingers in view and the camera's artefacts -- through their own perception
(:class:`~vaplan.sim.picking.pick_operators.HumanEyes`). What they selected is handed to the outcome
detector (the judge), which alone looks at the simulator's ground truth.
"""

from __future__ import annotations

import math

import numpy as np

from vaplan.sim.operator_model import OperatorModel
from vaplan.sim.picking import pick_judge as judge
from vaplan.sim.picking.pick_autonomous import MODULE_TIMEOUT, PROCESSING_TIME, close_and_lift
from vaplan.sim.picking.pick_operators import JOY_ROLL, JOY_SPEED, HumanEyes, Seen
from vaplan.sim.picking.pick_perception import hud_frame, item_colours
from vaplan.sim.picking.pick_state import TrialState
from vaplan.sim.picking.pick_world import CONTROL_DT, FINGER_LENGTH

__all__ = ["MANUAL", "select_at", "nearest_to_centre"]


class _Glances:
    """The operator's looks at the HUD over time, for acting on a ``latency``-old one."""

    def __init__(self, st: TrialState, eyes: HumanEyes, *, depth: bool) -> None:
        self.st, self.eyes, self.depth = st, eyes, depth
        self.history: list[tuple[float, Seen | None]] = []

    def look(self) -> Seen | None:
        c = self.st.cell
        seen = self.eyes.look(hud_frame(c, self.eyes.rng, depth=self.depth), self.st.operator)
        self.history.append((c.time, seen))
        return seen

    def delayed(self) -> Seen | None:
        """The most recent look at least ``latency`` seconds old."""
        t = self.st.cell.time - self.eyes.op.latency
        best = None
        for tt, s in self.history:
            if tt <= t + 1e-9:
                best = s
            else:
                break
        return best if best is not None else (self.history[0][1] if self.history else None)


def _eyes(st: TrialState, op: OperatorModel, rng) -> HumanEyes:
    c = st.cell
    return HumanEyes(op, rng, item_colours(c.width, c.height), finger_length=FINGER_LENGTH)


def _think(st: TrialState, op: OperatorModel, rng) -> None:
    t = op.decision_time(rng, spread=0.35)
    st.cell.hold()
    st.cell.advance(max(1, int(round(t / CONTROL_DT))))


def _choose(st: TrialState, eyes: HumanEyes):
    """The operator picks their target on the HUD; the judge learns which object it is."""
    got = eyes.choose(hud_frame(st.cell, eyes.rng, depth=False), item=st.wanted)
    if got is None:
        return None
    sight, mask = got
    st.operator = sight
    if st.target is None:
        f = st.cell.frame(segmentation=True, gripper=True, depth=False)  # the judge's eye
        st.target = judge.object_of_region(f, mask, purity=0.5, coverage=0.2)
    return sight


def _joystick(st: TrialState, op: OperatorModel, rng, axis: str, *, max_time: float = MODULE_TIMEOUT):
    """Drive one control mode (``xy``, ``roll`` or ``z``) until the operator judges it done."""
    c = st.cell
    eyes = _eyes(st, op, rng)
    glances = _Glances(st, eyes, depth=axis == "z")
    g = max(1, int(round(op.glance / CONTROL_DT)))
    t0 = c.time
    k = 0
    cx, cy = (c.width - 1) / 2, (c.height - 1) / 2
    calm = 0
    while c.time - t0 < max_time:
        if k % g == 0:
            glances.look()
        k += 1
        seen = glances.delayed()
        if seen is None or (axis == "z" and seen.togo is None):
            if glances.history and glances.history[-1][1] is None and c.time - t0 > op.latency + 0.5:
                return "target lost from view"
            c.hold()
            c.advance()
            continue
        a = op.aggressiveness
        hn = rng.normal(0.0, op.hand_noise)
        if axis == "xy":
            ex, ey = seen.col - cx, -(seen.row - cy)
            calm = calm + 1 if math.hypot(ex, ey) < op.tolerance_px else 0
            jx = np.clip(a * ex / 40.0 + hn, -1, 1)
            jy = np.clip(a * ey / 40.0 + rng.normal(0.0, op.hand_noise), -1, 1)
            c.command(JOY_SPEED * jx, JOY_SPEED * jy, 0.0, 0.0) if calm == 0 else c.hold()
        elif axis == "roll":
            e = 0.0 if seen.angle is None else seen.angle
            calm = calm + 1 if abs(e) < op.tolerance_angle else 0
            j = np.clip(a * e / math.radians(20.0) + hn, -1, 1)
            c.command(0.0, 0.0, 0.0, JOY_ROLL * j) if calm == 0 else c.hold()
        else:  # z: lower to the grasp height
            e = -seen.togo
            calm = calm + 1 if abs(e) < op.tolerance_height else 0
            # near the table people ease off the stick (half deflection within 3 cm)
            j = np.clip(a * e / 0.10, -1, 1) * (0.5 if abs(e) < 0.03 else 1.0) + hn
            c.command(0.0, 0.0, JOY_SPEED * float(np.clip(j, -1, 1)), 0.0) if calm == 0 else c.hold()
        c.advance()
        if judge.bad_contact(st):
            return None
        if calm >= 3:
            break
    else:
        return "timeout"
    # one more look: re-attempt if it now looks wrong (soft error)
    c.hold()
    c.advance(max(1, int(round(op.latency / CONTROL_DT))))
    seen = glances.look()
    if seen is None:
        return "target lost from view"
    if axis == "xy":
        bad = math.hypot(seen.col - cx, seen.row - cy) > op.recheck * op.tolerance_px
    elif axis == "roll":
        bad = seen.angle is not None and abs(seen.angle) > op.recheck * op.tolerance_angle
    else:
        bad = seen.togo is not None and abs(seen.togo) > op.recheck * op.tolerance_height
    return "retry" if bad else "ok"


def _op_target(st: TrialState, rng, op) -> str | None:
    if st.operator is None and _choose(st, _eyes(st, op, rng)) is None:
        return "no target in view"
    return None


def manual_xy(mods, st, ctx, rng, op):
    """P1 manual: XY mode on the joystick, centring the chosen target in the image."""
    if ctx.retry == 0:
        _think(st, op, rng)
    return _op_target(st, rng, op) or _joystick(st, op, rng, "xy") or "ok"


def manual_roll(mods, st, ctx, rng, op):
    """P2 manual: roll mode, aligning the yaw line with the target's short side."""
    if ctx.retry == 0:
        _think(st, op, rng)
    return _op_target(st, rng, op) or _joystick(st, op, rng, "roll") or "ok"


def manual_height(mods, st, ctx, rng, op):
    """P4 manual: Z mode, lowering the gripper by the HUD's distance readouts."""
    if ctx.retry == 0:
        _think(st, op, rng)
    return _op_target(st, rng, op) or _joystick(st, op, rng, "z") or "ok"


def manual_select(mods, st, ctx, rng, op):
    """P3 manual: the operator clicks the target they see in the image; the tracker takes the
    detected region under the click (Object Identification mode, Fig. 2.7)."""
    _think(st, op, rng)
    eyes = _eyes(st, op, rng)
    sight = st.operator or _choose(st, eyes)
    if sight is None:
        return "no target in view"
    seen = eyes.look(hud_frame(st.cell, rng, depth=False), sight)
    if seen is None:
        return "no target in view"
    return select_at(mods, st, rng, (seen.col, seen.row))


def nearest_to_centre(cell) -> int | None:
    """The target object whose projection is nearest the image centre (outcome detection only)."""
    best, bd = None, 1e9
    for i in range(cell.scene.n_targets):
        col, row, _ = cell.project(cell.object_position(i), true_camera=True)
        d = math.hypot(col - (cell.width - 1) / 2, row - (cell.height - 1) / 2)
        if math.isfinite(d) and d < bd:
            best, bd = i, d
    return best


def select_at(mods, st: TrialState, rng, click):
    """The tracker takes the detected region under (or nearest to) an image click."""
    c = st.cell
    f, depth, regions = mods.eyes.perceive(st, rng, segmentation=True)
    if not regions:
        return ("click selects nothing", PROCESSING_TIME)
    col, row = int(round(click[0])), int(round(click[1]))
    inside = [(r, n) for r, n in regions
              if 0 <= row < r.mask.shape[0] and 0 <= col < r.mask.shape[1] and r.mask[row, col]]
    r, n = inside[0] if inside else min(regions, key=lambda rn: math.hypot(rn[0].centroid[0] - click[0],
                                                                           rn[0].centroid[1] - click[1]))
    st.estimate = mods.eyes.estimate_from(st, r, n, depth)
    st.target = judge.object_of_region(f, r.mask)
    if st.target is None or st.target >= c.scene.n_targets:
        return ("wrong object selected", PROCESSING_TIME)
    return ("ok", PROCESSING_TIME)


def manual_grasp(mods, st, ctx, rng, op):
    """P5 manual: gripper toggle, wait to see it closed, Z up."""
    if ctx.retry == 0:
        _think(st, op, rng)
    bad = _op_target(st, rng, op)
    if bad:
        return bad
    close_and_lift(st, close_wait=0.6 + 2 * op.latency, lift_speed=JOY_SPEED)
    return "ok"


#: Subtask -> manual module.
MANUAL = {"P1": manual_xy, "P2": manual_roll, "P3": manual_select, "P4": manual_height, "P5": manual_grasp}
