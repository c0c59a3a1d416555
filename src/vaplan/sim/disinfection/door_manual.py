"""The manual modules P1-P7 of the disinfection cell: a simulated operator deciding only from the HUD
(:mod:`~vaplan.sim.disinfection.door_operators`: the RGB frame, the left/centre/right distance
readouts, the tool's range readout and the system's overlays -- the marker of the coverage start and
the tool reticle), with their own noise, latency and decision time. In manual P6/P7 the kinematic
bounds reduce the operator's degrees of freedom (Fig. 4.8): the tool keeps pointing at the handle
and P7's joystick moves the nozzle along the coverage loop.

Each ``manual_*(st, rng, op)`` returns ``(verdict, seconds)``: ``"ok"``, ``"retry"`` (a
re-attempt) or a fault's reason, and the operator's decision and reaction time.
"""

from __future__ import annotations

import math

import numpy as np

from vaplan.sim.disinfection.coverage import coverage_path
from vaplan.sim.disinfection.door_judge import JUDGE, Judge
from vaplan.sim.disinfection.door_motion import JOY_ARM, JOY_BASE, JOY_YAW, follow, turn_base
from vaplan.sim.disinfection.door_operators import click_to_world, hud_readouts, seen_handle, think
from vaplan.sim.disinfection.door_state import MODULE_TIMEOUT, TrialState
from vaplan.sim.disinfection.door_world import CAMERA_STANDOFF, SPRAY_STANDOFF
from vaplan.sim.operator_model import PERSISTENCE, OperatorModel

__all__ = ["MANUAL", "SEARCH", "TRACK_GATE"]

#: P1's search when the operator sees no handle: turn (rad) and step forward (m) before the next look.
SEARCH = ((-0.17, 0.0), (0.34, 0.0), (-0.17, 0.2))

def manual_target(st: TrialState, rng, op: OperatorModel):
    """P1: the operator finds the handle on the HUD and clicks it; the system marks the click, and
    while the mark looks off the handle by more than their tolerance they click again (at most
    twice more; their misjudgement of the picture partly persists). Seeing no handle, they search:
    turn the robot right, then left, then step closer (:data:`SEARCH`) and look again."""
    c = st.cell
    extra = think(st, op, rng)
    for turn, step in (*SEARCH, (None, 0.0)):
        bias = rng.normal(0, op.px_noise * PERSISTENCE, 4)
        f, centre, _box = seen_handle(st, op, rng, bias)
        extra += op.latency + 1.0  # searching the picture
        if centre is not None:
            clicks = [centre]
            for _ in range(2):
                _f, now, _b = seen_handle(st, op, rng, bias)
                if now is None or np.hypot(*(np.mean(clicks, axis=0) - now)) <= op.tolerance_px:
                    break
                clicks.append(now)
                extra += op.latency + 1.0
            p = click_to_world(st, *np.mean(clicks, axis=0))
            if p is not None:
                st.target = p
                return "ok", extra
        if turn is None:
            break
        for _ in range(int(round(abs(turn) / JOY_YAW / 0.05))):  # the turn at full joystick
            c.drive(0.0, 0.0, math.copysign(JOY_YAW, turn))
            c.advance(1)
        for _ in range(int(round(step / JOY_BASE / 0.05))):
            c.drive(JOY_BASE, 0.0, 0.0)
            c.advance(1)
        c.hold()
        c.advance(4)
        if c.collisions:
            return JUDGE.collision(st), extra
    return "operator found no handle", extra

def manual_align(st: TrialState, rng, op: OperatorModel):
    """P2: the operator drives the base with the joystick until the HUD's left and right readouts
    agree and the centre readout shows the stand-off."""
    c = st.cell
    extra = think(st, op, rng)
    steps = max(1, int(round(op.glance / 0.05)))
    pending = []
    for _ in range(int(MODULE_TIMEOUT / (0.05 * steps))):
        left, centre, right = hud_readouts(st, op, rng)  # P2 is done on the readouts: no picture
        pending.append((left, centre, right))
        lag = int(round(op.latency / (0.05 * steps)))
        if len(pending) <= lag:
            c.advance(steps)
            continue
        left, centre, right = pending[-1 - lag]
        if not all(math.isfinite(v) for v in (left, centre, right)):
            c.advance(steps)
            continue
        e_d = centre - CAMERA_STANDOFF
        e_y = left - right
        if abs(e_d) < op.tolerance_height and abs(e_y) < op.tolerance_height:
            c.hold()
            # one more look: a re-attempt if it looks off after stopping
            l2, c2, r2 = hud_readouts(st, op, rng)
            if all(math.isfinite(v) for v in (l2, c2, r2)) and abs(c2 - CAMERA_STANDOFF) > op.recheck * op.tolerance_height * 2:
                return "retry", extra
            return "ok", extra
        a = op.aggressiveness
        fwd = JOY_BASE * float(np.clip(a * e_d / 0.4 + rng.normal(0, op.hand_noise), -1, 1))
        yaw = -JOY_YAW * float(np.clip(a * e_y / 0.15 + rng.normal(0, op.hand_noise), -1, 1)) if abs(e_d) < 0.3 else 0.0
        c.drive(fwd, 0.0, yaw)
        c.advance(steps)
        if c.collisions:
            return JUDGE.collision(st), extra
    return "operator ran out of time", extra

#: Manual P3: a patch further than this from where the operator saw the handle last is something
#: else (pixels; the handle moves a few pixels between glances).
TRACK_GATE = 40.0

def manual_track(st: TrialState, rng, op: OperatorModel):
    """P3: the operator slides the base sideways until the handle sits on the HUD's centre line
    (where the arm works), judging from their last few glances; a handle out of the picture is
    looked for on the side they last saw it. They keep their eyes on the handle: each glance looks
    for it near where they saw it last (the P1 mark at first), a patch further than
    :data:`TRACK_GATE` is something else (the robot's own arm), and after three such glances they
    look at the whole picture again. Seeing no handle and knowing no side, they turn the robot
    right, then left (:data:`SEARCH`'s turns); seen while turned, they turn back and slide that
    way, else they sweep sideways (right 2 s, left 4 s, ...). A repeated attempt in the trial (the last one failed) starts
    with another correction: one slide by the P1 mark's offset from the arm's line (the system's
    readout of the clicked point), then the fine tracking."""
    c = st.cell
    extra = think(st, op, rng)
    st.tracks += 1
    steps = max(1, int(round(op.glance / 0.05)))
    want_col = (c.width - 1) / 2
    seen: list[float] = []
    last_side = 0.0
    anchor = None
    if st.target is not None:
        last_side = float(np.sign(-c.to_base(st.target)[1]))
        if st.tracks > 1:  # the slide they judge from the mark's offset, at half joystick
            offset = float(c.to_base(st.target)[1]) * (1 + rng.normal(0, op.height_noise))
            for _ in range(int(round(abs(offset) / (JOY_BASE * 0.5) / 0.05))):
                c.drive(0.0, math.copysign(JOY_BASE * 0.5, offset), 0.0)
                c.advance(1)
            c.hold()
            c.advance(4)
            extra += op.latency
            if c.collisions:
                return JUDGE.collision(st), extra
        col, row, z = c.project(st.target)
        anchor = np.array([col, row]) if z > 0 else None
    missed = 0
    search = [turn for turn, _step in SEARCH if turn]
    turned = 0.0
    sweep = left_in = 0
    for _ in range(int(MODULE_TIMEOUT / (0.05 * steps))):
        f, centre, _ = seen_handle(st, op, rng, near=anchor)
        a = op.aggressiveness
        if centre is not None and anchor is not None and np.hypot(*(centre - anchor)) > TRACK_GATE:
            centre = None  # not the handle they were following
            missed += 1
            if missed >= 3:
                anchor, missed = None, 0
        if turned and (centre is not None or not search):
            # seen while turned (or not at all): turn back, then slide the way it was
            last_side = -math.copysign(1.0, turned) if centre is not None else 1.0
            sweep = left_in = 0 if centre is not None else int(2.0 / (0.05 * steps))
            turn_base(st, -turned)
            turned, centre, anchor = 0.0, None, None
            extra += op.latency
        if centre is None and last_side == 0.0 and search:
            turn = search.pop(0)  # nowhere in the picture and no side known: look around
            turn_base(st, turn)
            turned += turn
            if c.collisions:
                return JUDGE.collision(st), extra
            continue
        if centre is None:
            seen.clear()
            if sweep:  # not found by looking around: sweep sideways, each leg twice as long
                left_in -= 1
                if left_in <= 0:
                    last_side, sweep = -last_side, 2 * sweep
                    left_in = sweep
            c.drive(0.0, -JOY_BASE * 0.3 * last_side, 0.0)  # towards where it was
            c.advance(steps)
            if c.collisions:
                return JUDGE.collision(st), extra
            continue
        anchor, missed, sweep = centre, 0, 0
        seen = (seen + [centre[0] - want_col])[-3:]
        e_px = float(np.mean(seen))
        last_side = float(np.sign(e_px))
        _l, dist, _r = hud_readouts(st, op, rng)
        e_d = (dist - CAMERA_STANDOFF) if math.isfinite(dist) else 0.0
        if abs(e_d) < 2 * op.tolerance_height:
            e_d = 0.0  # P2 set the distance; only a clear error is corrected here
        if len(seen) == 3 and abs(e_px) < op.tolerance_px and e_d == 0.0:
            c.hold()
            p = click_to_world(st, *centre)
            st.target = p if p is not None else st.target
            return "ok", extra + op.latency
        left = -JOY_BASE * 0.5 * float(np.clip(a * e_px / 60 + rng.normal(0, op.hand_noise), -1, 1))
        fwd = JOY_BASE * 0.5 * float(np.clip(a * e_d / 0.3 + rng.normal(0, op.hand_noise), -1, 1))
        c.drive(fwd, left, 0.0)
        c.advance(steps)
        if c.collisions:
            return JUDGE.collision(st), extra
    return "operator ran out of time", extra

def manual_bounds(st: TrialState, rng, op: OperatorModel):
    """P4: the operator marks the handle's corners on the HUD (a still picture: the robot is held)
    and the system draws the box; while the drawn box looks off the handle by more than their
    tolerance they mark it again (at most twice more), the box being the mean of their marks. The
    system turns the box into bounds: its centre clicked (depth under it), its size at that
    depth. A confident operator also names the coverage model while doing so (the manual P4 -> P6
    path)."""
    extra = think(st, op, rng) + 2.0  # two clicks
    bias = rng.normal(0, op.px_noise * PERSISTENCE, 4)  # how they misjudge this picture's corners
    f, centre, box = seen_handle(st, op, rng, bias)
    if centre is None:
        return "operator found no handle", extra
    marks = [box]
    for _ in range(2):
        _f, _c, now = seen_handle(st, op, rng, bias)  # the same picture, a fresh look
        drawn = np.mean(marks, axis=0)
        if now is None or np.hypot(*((drawn[:2] + drawn[2:]) / 2 - (now[:2] + now[2:]) / 2)) <= op.tolerance_px:
            break
        marks.append(now)
        extra += 2.0 + op.latency
    c0, r0, c1, r1 = np.mean(marks, axis=0)
    p = click_to_world(st, (c0 + c1) / 2, (r0 + r1) / 2)
    if p is None:
        return "bounds click on no depth", extra
    depth = float(st.cell.to_base(p)[0] - 0.09)
    half_w = max(abs(c1 - c0) / 2 / f.focal * depth, 0.008)
    half_h = max(abs(r1 - r0) / 2 / f.focal * depth, 0.008)
    st.centre = p
    st.half = np.array([0.012, half_w, half_h])
    aspect = half_w / half_h
    if rng.random() < 0.5 and (aspect > 2.2 or aspect < 1 / 2.2):  # obvious shapes named at once
        st.model = "lever" if aspect > 1 else "bar"
    else:
        st.model = None
    return "ok", extra

def manual_mode(st: TrialState, rng, op: OperatorModel):
    """P5: the operator names the handle type from the picture."""
    extra = think(st, op, rng) + 1.0
    f, centre, box = seen_handle(st, op, rng)
    if box is None:
        return "operator found no handle", extra
    w, h = abs(box[2] - box[0]) + 1, abs(box[3] - box[1]) + 1
    judged = math.log(w / h) + rng.normal(0, op.angle_noise * 2)
    st.model = "lever" if judged > 0.47 else "bar" if judged < -0.47 else "knob"
    return "ok", extra

def manual_place(st: TrialState, rng, op: OperatorModel):
    """P6: the operator moves the nozzle (the tool keeps aiming at the bounds' centre, Fig. 4.8)
    until the HUD's tool reticle (the nozzle tip, drawn from the arm's kinematics) sits on its
    marker of the coverage start and the tool's range readout to the start shows zero. Both marks
    are overlays the system draws, so the glance renders no picture; the operator judges their
    positions with their own noise, acts on a glance ``latency`` old and eases off near the mark."""
    c = st.cell
    start = Judge.start_point(st)
    if start is None:
        return "no coverage plan", 0.0
    extra = think(st, op, rng)
    steps = max(1, int(round(op.glance / 0.05)))
    aim = st.centre
    lag = int(round(op.latency / (0.05 * steps)))
    pending: list[tuple[np.ndarray, float]] = []
    fresh = math.sqrt(1 - PERSISTENCE**2)
    b_px, b_r = rng.normal(0, op.px_noise, 2), rng.normal()  # misjudgements drifting from glance to glance
    for _ in range(int(MODULE_TIMEOUT / (0.05 * steps))):
        mark = np.array(c.project(start)[:2])
        tip = np.array(c.project(c.nozzle)[:2])
        # the tool's range readout: how much nearer the door the start lies than the tip, read
        # against the tip's distance to the bounds (relative error height_noise)
        rng_err = float(c.to_base(start)[0] - c.to_base(c.nozzle)[0])
        reach = abs(float(c.to_base(st.centre)[0] - c.to_base(c.nozzle)[0]))
        if not np.all(np.isfinite(mark)) or not np.all(np.isfinite(tip)):
            return "coverage start out of view", extra
        b_px = PERSISTENCE * b_px + rng.normal(0, op.px_noise * fresh, 2)
        b_r = PERSISTENCE * b_r + rng.normal(0, fresh)
        pending.append((mark - tip + b_px, rng_err + b_r * op.height_noise * reach))
        if len(pending) <= lag:
            c.advance(steps)
            continue
        e, r_err = pending[-1 - lag]
        if np.all(np.abs(e) < op.tolerance_px) and abs(r_err) < op.tolerance_height * 0.5:
            c.hold()
            return "ok", extra + op.latency
        a = op.aggressiveness
        near = 0.5 if float(np.max(np.abs(e))) < 4 * op.tolerance_px else 1.0  # easing off near the mark
        v_left = -JOY_ARM * near * float(np.clip(a * e[0] / 40 + rng.normal(0, op.hand_noise), -1, 1))
        v_up = -JOY_ARM * near * float(np.clip(a * e[1] / 40 + rng.normal(0, op.hand_noise), -1, 1))
        v_fwd = JOY_ARM * near * float(np.clip(a * r_err / 0.1 + rng.normal(0, op.hand_noise * 0.5), -1, 1))
        c.reach((v_fwd, v_left, v_up), aim)
        c.advance(steps)
        if c.collisions:
            return JUDGE.collision(st), extra
    return "operator ran out of time", extra

def manual_cover(st: TrialState, rng, op: OperatorModel):
    """P7: the operator pushes the nozzle along the coverage loop (one joystick axis: progress
    along the bounded path, Fig. 4.8) with the spray on, and stops when they judge it done."""
    if st.centre is None or st.half is None:
        return "no coverage plan", 0.0
    pos, aims = coverage_path(st.centre, st.half, st.model or "knob", standoff=SPRAY_STANDOFF)
    extra = think(st, op, rng)
    total = float(np.sum(np.linalg.norm(np.diff(pos, axis=0), axis=1)))
    believed = total * (1.0 + rng.normal(0, 0.3 * op.hand_noise))  # when they think they are round
    done = 0.0

    def joystick(dt):
        nonlocal done
        if done >= believed:
            return 0.0
        v = 0.06 * op.aggressiveness * float(np.clip(1 + rng.normal(0, 2 * op.hand_noise), 0.2, 2.0))
        done += v * dt
        return v * dt

    if not follow(st, pos, aims, progress=joystick):
        return JUDGE.collision(st), extra
    return "ok", extra + op.latency

MANUAL = {"P1": manual_target, "P2": manual_align, "P3": manual_track, "P4": manual_bounds, "P5": manual_mode,
           "P6": manual_place, "P7": manual_cover}
