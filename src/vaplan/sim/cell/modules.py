"""Subtasks P1-P5 (thesis section 6.1) as executive modules acting on the MuJoCo cell.

:class:`CellModules` is a module provider for :class:`vaplan.runtime.Executive` (``modules=``): it
owns one :class:`~vaplan.sim.cell.world.Cell` per trial (a new random layout whenever
``ctx.trial_id`` changes) and returns, for each node and mode,

- **autonomous** modules built from the perception (:func:`vaplan.vision.detect`, the Ch. 2
  :class:`~vaplan.vision.HistogramRecogniser`, :func:`~vaplan.vision.plane_distance`) and the
  sliding-mode controller (:class:`vaplan.control.BinPickingController`, Eq. 4.10-4.14);
- **manual** modules driven by a simulated operator (:mod:`vaplan.sim.cell.operators`) through
  joystick axis commands, the same :meth:`Cell.command` interface a live operator uses;
- the fixed steps (start, the order choice) as zero-time successors.

Every module reports its duration in *simulated* seconds. After it, the simulator's outcome
detector (:mod:`vaplan.sim.cell.outcomes`) turns what physically happened into the result: hard
faults (collision with the table or a non-target, target lost from view, wrong object, failed grasp,
drop) end the module with :class:`~vaplan.runtime.Fault`; operator re-attempts are
:class:`~vaplan.runtime.Retry` (soft errors).

Perception runs every :data:`PERCEPTION_PERIOD` seconds; between frames the robot predicts the
target from its own odometry (the target is static; its estimate is kept in world coordinates,
Fig. 4.15's constant camera-gripper transform).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field

import numpy as np

from vaplan.runtime.outcomes import Fault, Retry, Success
from vaplan.sim.cell import outcomes as judge
from vaplan.sim.cell.operators import JOY_ROLL, JOY_SPEED, OperatorModel
from vaplan.sim.cell.world import (
    CONTROL_DT,
    FINGER_LENGTH,
    IMAGING_HEIGHT,
    Cell,
    CellScene,
    generate_cell_scene,
)

__all__ = ["CellModules", "TrialState", "PERCEPTION_PERIOD", "PROCESSING_TIME", "recogniser"]

#: Seconds between camera frames in the autonomous modules.
PERCEPTION_PERIOD = 1.0
#: Image-processing time of a stationary detection (P3), seconds (the ARNA pipeline's latency).
PROCESSING_TIME = 1.0
#: Give up after this long (a timeout is a hard fault).
MODULE_TIMEOUT = 20.0

_CTRL = None


def _controller():
    global _CTRL
    if _CTRL is None:
        from vaplan.control import BinPickingController

        _CTRL = BinPickingController(x_near_gain=0.05)
    return _CTRL


def _wrap_half_pi(a: float) -> float:
    a = (a + math.pi / 2) % math.pi - math.pi / 2
    return math.pi / 2 if a <= -math.pi / 2 + 1e-12 else a


_RECOGNISERS: dict[tuple[int, int], object] = {}


def recogniser(width: int, height: int):
    """The Ch. 2 histogram recogniser trained on the four target items (rendered once per process
    from three reference layouts; the robot knows its four items, as the thesis' module did)."""
    key = (width, height)
    if key in _RECOGNISERS:
        return _RECOGNISERS[key]
    from vaplan.vision import HistogramRecogniser

    rec = HistogramRecogniser(max_distance=0.6)
    for seed in (101, 102, 103):
        cell = Cell(generate_cell_scene("uncluttered", seed=seed, n_clutter=0), width=width, height=height)
        f = cell.frame()
        for i in range(cell.scene.n_targets):
            mask = f.segmentation == i
            if mask.sum() >= 20:
                rec.add(f"target{i}", f.rgb, mask)
        cell.close()
    _RECOGNISERS[key] = rec
    return rec


@dataclass
class Estimate:
    """The robot's estimate of the tracked target, in world coordinates."""

    name: str | None
    xy: np.ndarray
    top: float  # world z of the target's top surface
    table: float  # world z of the work surface
    angle: float | None  # world angle of the closing direction (None: round)
    misses: int = 0


@dataclass
class TrialState:
    """What persists between the modules of one trial."""

    trial_id: str
    cell: Cell
    target: int | None = None  # the object being picked (ground truth, for the outcome detector)
    estimate: Estimate | None = None  # the robot's tracked target
    op_target: int | None = None  # the object the operator is working on
    lifted: bool = False
    log: list = field(default_factory=list)


def _seed_of(*parts) -> int:
    return int.from_bytes(hashlib.sha256("/".join(map(str, parts)).encode()).digest()[:8], "little")


class CellModules:
    """Module provider running the picking cell (see the module docstring).

    Parameters
    ----------
    condition : "uncluttered" | "cluttered"
    seed : int
        Layouts, sensor noise and operator noise derive from ``(seed, trial_id)``, so a trial is
        reproducible whatever else ran before it.
    operators : mapping name -> OperatorModel
        The simulated operators, looked up by ``ctx.operator_id`` (a default operator otherwise).
    width, height : camera resolution.
    scenes : callable, optional
        ``scenes(trial_id) -> CellScene`` overriding the random layouts (tests).
    """

    def __init__(self, condition: str = "uncluttered", *, seed: int = 0,
                 operators: dict[str, OperatorModel] | None = None, width: int = 320, height: int = 240,
                 scenes=None, live=None, live_timeout: float | None = 600.0) -> None:
        self.condition = condition
        self.seed = seed
        self.operators = dict(operators or {})
        self.default_operator = OperatorModel("default")
        self.width, self.height = width, height
        self.scenes = scenes
        self.live = live
        self.live_timeout = live_timeout
        self.state: TrialState | None = None
        self.frames = 0
        self.sim_seconds = 0.0

    # -- provider ---------------------------------------------------------------------------
    def module_for(self, node: str, mode: str):
        def run(ctx, _mode=mode):
            return self.execute(ctx, _mode)

        return run

    def _state(self, ctx) -> TrialState:
        st = self.state
        if st is None or st.trial_id != ctx.trial_id:
            if st is not None:
                self._finish(st)
            sc: CellScene = (self.scenes(ctx.trial_id) if self.scenes is not None else
                             generate_cell_scene(self.condition, seed=_seed_of(self.seed, ctx.trial_id) % 2**31))
            st = self.state = TrialState(ctx.trial_id, Cell(sc, width=self.width, height=self.height))
        return st

    def _finish(self, st: TrialState) -> None:
        self.frames += st.cell.frames_rendered
        self.sim_seconds += st.cell.time
        st.cell.close()

    def close(self) -> None:
        if self.state is not None:
            self._finish(self.state)
            self.state = None

    def execute(self, ctx, mode: str):
        """Run the module for ``ctx.node`` in ``mode`` on this trial's cell."""
        node = ctx.task.nodes[ctx.node]
        if node.kind == "fixed" or mode == "fixed":
            if ctx.node == ctx.task.start:
                self._state(ctx)  # a fresh layout for the trial
            return Success(ctx.successors[0], 0.0)
        st = self._state(ctx)
        sub = ctx.subtask
        rng = np.random.default_rng(_seed_of(self.seed, ctx.trial_id, ctx.node, mode, ctx.retry, ctx.attempt))
        # P1 autonomous needs a selected target: dispatch to P3 first (section 6.1)
        if sub == "P1" and mode == "autonomous" and st.estimate is None:
            nxt = [s for s in ctx.successors if ctx.task.nodes[s].subtask == "P3"]
            if nxt:
                return Success(nxt[0], 0.0)
        t0 = st.cell.time
        st.cell.collisions.clear()
        live = self.live
        if live is not None:
            live.attach(st, subtask=sub, autonomous=mode == "autonomous")
        if mode == "autonomous" and live is not None:
            with live.lock:
                out = _AUTO[sub](self, st, ctx, rng)
        elif mode == "autonomous":
            out = _AUTO[sub](self, st, ctx, rng)
        elif live is not None:
            out = self._live_manual(st, sub, rng)
        else:
            op = self.operators.get(ctx.operator_id, self.default_operator).at_trial(ctx.trial_index)
            out = _MANUAL[sub](self, st, ctx, rng, op)
        dur = st.cell.time - t0 + (out[1] if isinstance(out, tuple) else 0.0)
        verdict = out[0] if isinstance(out, tuple) else out
        st.cell.hold()
        if isinstance(verdict, str) and verdict not in ("ok", "retry"):
            return Fault(verdict, dur)
        hard = judge.check(st, sub)
        if hard is not None:
            return Fault(hard, dur)
        if verdict == "retry":
            return Retry("operator re-attempt", dur)
        return Success(ctx.successors[0], dur)

    def _live_manual(self, st: TrialState, sub: str, rng):
        """A manual subtask done by the live operator in the teleop session."""
        if sub == "P3":
            ans, click = self.live.wait_manual(self.live_timeout)
            if ans != "ok" or click is None:
                return ans if ans != "ok" else "no click"
            with self.live.lock:
                return _select_at(self, st, rng, click)
        ans, _ = self.live.wait_manual(self.live_timeout)
        if sub == "P1" and st.target is None:
            # the operator's intent, for the outcome detector: the target they centred
            with self.live.lock:
                st.target = _nearest_to_centre(st.cell)
        if sub == "P5" and ans == "ok" and st.target is None:
            with self.live.lock:
                c = st.cell
                up = [i for i in range(len(c.scene.objects)) if c.object_position(i)[2] - c.initial_z[i] > judge.LIFT]
                st.target = up[0] if up else None
        return ans

    # -- perception -------------------------------------------------------------------------
    def perceive(self, st: TrialState, rng, *, segmentation: bool = False, window=None):
        """One noisy RGB-D frame and the detected, recognised regions ``[(region, name)]``.

        ``window = (x0, y0, w, h)``: detect only in that part of the image (tracking: a window of
        half the image around the predicted target, 4x less perception work); region centroids
        and masks are then in window coordinates, ``frame.offset`` says where the window is."""
        from vaplan.vision import DetectOptions, detect

        f = st.cell.frame(segmentation=segmentation)
        rgb0, depth0 = f.rgb, f.depth
        x0 = y0 = 0
        opts = None
        if window is not None:
            x0, y0, w, h = window
            rgb0, depth0 = rgb0[y0:y0 + h, x0:x0 + w], depth0[y0:y0 + h, x0:x0 + w]
            opts = DetectOptions(max_area_fraction=0.6)
        depth = depth0 + (0.0015 * rng.standard_normal(depth0.shape, dtype=np.float32))
        depth[rng.random(depth.shape, dtype=np.float32) < 0.002] = 0.0
        noise = 2.0 * rng.standard_normal(rgb0.shape, dtype=np.float32)
        rgb = np.clip(rgb0.astype(np.float32) + noise, 0, 255).astype(np.uint8)
        try:
            regions = detect(rgb, depth) if opts is None else detect(rgb, depth, opts)
        except Exception:  # noqa: BLE001 - a perception failure is "nothing seen"
            regions = []
        rec = recogniser(self.width, self.height)
        out = [(r, rec.recognise(rgb, r.mask).name) for r in regions]
        self._offset = (x0, y0)
        return f, depth, out

    def _unproject(self, st: TrialState, col: float, row: float, zc: float) -> np.ndarray:
        c = st.cell
        x, y, _, r = c.pose
        cx, cy = (c.width - 1) / 2, (c.height - 1) / 2
        u = (col - cx) * zc / c.focal
        v = -(row - cy) * zc / c.focal
        cr, sr = math.cos(r), math.sin(r)
        return np.array([x + cr * u - sr * v, y + sr * u + cr * v])

    def _estimate_from(self, st: TrialState, region, name, depth, offset=(0, 0)) -> Estimate:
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
        return Estimate(name, self._unproject(st, col, row, zc), z - zc, table, ang)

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
            if est.name is not None and name is not None and name != est.name:
                continue
            if name is None and est.name is not None:
                continue
            d = math.hypot(r.centroid[0] - pu, r.centroid[1] - pv) if math.isfinite(pu) else 1e9
            if d < bd:
                best, bd = r, d
        gate = 0.25 * c.width
        if best is None or bd > gate:
            est.misses += 1
            return est.misses < 3
        new = self._estimate_from(st, best, est.name, depth, (x0, y0))
        est.xy = new.xy
        est.top = new.top
        est.table = new.table
        if new.angle is not None or best.elongation < 1.25:
            est.angle = new.angle
        est.misses = 0
        return True

    def select_nearest(self, st: TrialState, rng, *, near=None, segmentation: bool = True):
        """The recognised target region nearest the image centre (or ``near``): the Ch. 6
        autonomous selection rule. Returns ``(region, name, frame, depth)`` or ``None``."""
        f, depth, regions = self.perceive(st, rng, segmentation=segmentation)
        c = st.cell
        px = near if near is not None else ((c.width - 1) / 2, (c.height - 1) / 2)
        cands = [(r, n) for r, n in regions if n is not None]
        if not cands:
            return None
        r, n = min(cands, key=lambda rn: math.hypot(rn[0].centroid[0] - px[0], rn[0].centroid[1] - px[1]))
        return r, n, f, depth


# ---------------------------------------------------------------------------------------------
# autonomous modules
# ---------------------------------------------------------------------------------------------


def _ensure_estimate(mods: CellModules, st: TrialState, rng) -> str | None:
    """After a manual P1 the robot has no track: take the recognised target nearest the centre."""
    if st.estimate is not None:
        return None
    got = mods.select_nearest(st, rng)
    if got is None:
        return "target lost from view"
    r, n, f, depth = got
    st.estimate = mods._estimate_from(st, r, n, depth)
    obj = judge.object_of_region(f, r.mask)
    if obj is None or obj >= st.cell.scene.n_targets:
        return "wrong object"
    if st.target is None:
        st.target = obj
    return None


def auto_select(mods: CellModules, st: TrialState, ctx, rng):
    """P3 autonomous: detect, recognise, take the target region nearest the image centre."""
    got = mods.select_nearest(st, rng)
    if got is None:
        return ("nothing recognised", PROCESSING_TIME)
    r, n, f, depth = got
    st.estimate = mods._estimate_from(st, r, n, depth)
    st.target = judge.object_of_region(f, r.mask)
    if st.target is None or st.target >= st.cell.scene.n_targets:
        return ("wrong object selected", PROCESSING_TIME)
    return ("ok", PROCESSING_TIME)


def _servo(mods: CellModules, st: TrialState, rng, error, *, done, axes: str):
    """Closed loop: every control period the sliding-mode command for ``error()``; a frame every
    :data:`PERCEPTION_PERIOD` s updates the estimate. Returns a verdict."""
    c = st.cell
    ctrl = _controller()
    per = max(1, int(round(PERCEPTION_PERIOD / CONTROL_DT)))
    t0 = c.time
    k = 0
    while c.time - t0 < MODULE_TIMEOUT:
        if k % per == 0:
            if not mods.track(st, rng):
                return "target lost from view"
        k += 1
        ex, ey, ez, eth = error()
        if done(ex, ey, ez, eth):
            return "ok"
        cmd = ctrl.command(ex if "x" in axes else 0.0, ey if "y" in axes else 0.0,
                           ez if "z" in axes else 0.0, eth if "r" in axes else 0.0)
        c.command(cmd.vx, cmd.vy, cmd.vz, cmd.wz)
        c.advance()
        if judge.bad_contact(st):
            return None  # the outcome detector reports it
    return "timeout"


def _cam_error(st: TrialState):
    c = st.cell
    est = st.estimate
    x, y, z, r = c.pose
    dx, dy = est.xy[0] - x, est.xy[1] - y
    cr, sr = math.cos(r), math.sin(r)
    u, v = cr * dx + sr * dy, -sr * dx + cr * dy
    return u, v


def auto_xy(mods: CellModules, st: TrialState, ctx, rng):
    """P1 autonomous: centre the camera (and gripper axis) over the tracked target."""
    bad = _ensure_estimate(mods, st, rng)
    if bad:
        return bad

    def error():
        u, v = _cam_error(st)
        return u, -v, 0.0, 0.0  # controller's y is the image-down axis (Eq. 4.11's sign)

    out = _servo(mods, st, rng, error, done=lambda ex, ey, ez, et: math.hypot(ex, ey) < 0.004, axes="xy")
    return out or "ok"


def auto_roll(mods: CellModules, st: TrialState, ctx, rng):
    """P2 autonomous: turn the gripper so the fingers close across the target's short side."""
    bad = _ensure_estimate(mods, st, rng)
    if bad:
        return bad

    def error():
        a = st.estimate.angle
        e = 0.0 if a is None else _wrap_half_pi(a - st.cell.pose[3])
        return 0.0, 0.0, 0.0, e

    out = _servo(mods, st, rng, error, done=lambda ex, ey, ez, et: abs(et) < math.radians(3.0), axes="r")
    return out or "ok"


def _grasp_height(est: Estimate) -> float:
    h = max(0.0, est.top - est.table)
    return est.table + max(0.25 * h, 0.005) + FINGER_LENGTH


def auto_height(mods: CellModules, st: TrialState, ctx, rng):
    """P4 autonomous: lower the gripper until the fingertips are at half the target's height."""
    bad = _ensure_estimate(mods, st, rng)
    if bad:
        return bad

    def error():
        return 0.0, 0.0, _grasp_height(st.estimate) - st.cell.pose[2], 0.0

    out = _servo(mods, st, rng, error, done=lambda ex, ey, ez, et: abs(ez) < 0.003, axes="z")
    return out or "ok"


def _close_and_lift(st: TrialState, *, close_wait: float, lift_speed: float, lift: float = 0.10):
    c = st.cell
    c.hold()
    c.set_gripper(True)
    c.advance(max(1, int(round(close_wait / CONTROL_DT))))
    c.command(0.0, 0.0, lift_speed, 0.0)
    c.advance(max(1, int(round(lift / lift_speed / CONTROL_DT))))
    c.hold()
    c.advance(int(round(0.5 / CONTROL_DT)))  # hold the lifted object


def auto_grasp(mods: CellModules, st: TrialState, ctx, rng):
    """P5 autonomous: open (already open), close, lift 10 cm, hold 0.5 s."""
    if st.target is None:
        bad = _ensure_estimate(mods, st, rng)
        if bad:
            return bad
    _close_and_lift(st, close_wait=0.6, lift_speed=0.2)
    return "ok"


_AUTO = {"P1": auto_xy, "P2": auto_roll, "P3": auto_select, "P4": auto_height, "P5": auto_grasp}


# ---------------------------------------------------------------------------------------------
# manual modules: a simulated operator on the joystick
# ---------------------------------------------------------------------------------------------


class _Eyes:
    """The operator's delayed, noisy view of the target (see vaplan.sim.cell.operators)."""

    def __init__(self, st: TrialState, op: OperatorModel, rng) -> None:
        self.st, self.op, self.rng = st, op, rng
        self.history: list[tuple[float, tuple | None]] = []

    def look(self):
        c = self.st.cell
        i = self.st.op_target
        p = c.object_position(i)
        col, row, zc = c.project(p)
        if not (math.isfinite(col) and 0 <= col < c.width and 0 <= row < c.height):
            seen = None
        else:
            n = self.rng.normal
            R = c.object_yaw_axes(i)
            ang = judge.world_grasp_angle(c.scene.objects[i], R)
            a = None if ang is None else _wrap_half_pi(ang - c.pose[3] + n(0.0, self.op.angle_noise))
            top = judge.object_top(c, i)
            togo = (c.pose[2] - FINGER_LENGTH) - 0.25 * top  # fingertip height above the grasp height
            seen = (col + n(0.0, self.op.px_noise), row + n(0.0, self.op.px_noise), a,
                    togo * (1.0 + n(0.0, self.op.height_noise)))
        self.history.append((c.time, seen))
        return seen

    def delayed(self):
        """The most recent look at least ``latency`` seconds old."""
        t = self.st.cell.time - self.op.latency
        best = None
        for tt, s in self.history:
            if tt <= t + 1e-9:
                best = s
            else:
                break
        return best if best is not None else (self.history[0][1] if self.history else None)


def _think(st: TrialState, op: OperatorModel, rng) -> None:
    mu = op.think
    s = 0.35
    t = float(rng.lognormal(math.log(mu) - s * s / 2, s))
    st.cell.hold()
    st.cell.advance(max(1, int(round(t / CONTROL_DT))))


def _choose_target(st: TrialState, rng, op: OperatorModel) -> int | None:
    """The operator picks the visible target nearest the image centre (they know the four items)."""
    c = st.cell
    best, bd = None, 1e9
    for i in range(c.scene.n_targets):
        col, row, _ = c.project(c.object_position(i))
        if not (math.isfinite(col) and 0 <= col < c.width and 0 <= row < c.height):
            continue
        d = math.hypot(col - (c.width - 1) / 2, row - (c.height - 1) / 2) + rng.normal(0.0, 4 * op.px_noise)
        if d < bd:
            best, bd = i, d
    return best


def _joystick(st: TrialState, op: OperatorModel, rng, axis: str, *, max_time: float = MODULE_TIMEOUT):
    """Drive one control mode (``xy``, ``roll`` or ``z``) until the operator judges it done."""
    c = st.cell
    eyes = _Eyes(st, op, rng)
    g = max(1, int(round(op.glance / CONTROL_DT)))
    t0 = c.time
    k = 0
    cx, cy = (c.width - 1) / 2, (c.height - 1) / 2
    calm = 0
    while c.time - t0 < max_time:
        if k % g == 0:
            eyes.look()
        k += 1
        seen = eyes.delayed()
        if seen is None:
            if eyes.history and eyes.history[-1][1] is None and c.time - t0 > op.latency + 0.5:
                return "target lost from view"
            c.hold()
            c.advance()
            continue
        col, row, ang, togo = seen
        a = op.aggressiveness
        hn = rng.normal(0.0, op.hand_noise)
        if axis == "xy":
            ex, ey = col - cx, -(row - cy)
            if math.hypot(ex, ey) < op.tolerance_px:
                calm += 1
            else:
                calm = 0
            jx = np.clip(a * ex / 40.0 + hn, -1, 1)
            jy = np.clip(a * ey / 40.0 + rng.normal(0.0, op.hand_noise), -1, 1)
            c.command(JOY_SPEED * jx, JOY_SPEED * jy, 0.0, 0.0) if calm == 0 else c.hold()
        elif axis == "roll":
            e = 0.0 if ang is None else ang
            calm = calm + 1 if abs(e) < op.tolerance_angle else 0
            j = np.clip(a * e / math.radians(20.0) + hn, -1, 1)
            c.command(0.0, 0.0, 0.0, JOY_ROLL * j) if calm == 0 else c.hold()
        else:  # z: lower to the grasp height
            e = -togo
            calm = calm + 1 if abs(e) < op.tolerance_height else 0
            j = np.clip(a * e / 0.10 + hn, -1, 1)
            c.command(0.0, 0.0, JOY_SPEED * j, 0.0) if calm == 0 else c.hold()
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
    seen = eyes.look()
    if seen is None:
        return "target lost from view"
    col, row, ang, togo = seen
    if axis == "xy":
        bad = math.hypot(col - cx, row - cy) > op.recheck * op.tolerance_px
    elif axis == "roll":
        bad = ang is not None and abs(ang) > op.recheck * op.tolerance_angle
    else:
        bad = abs(togo) > op.recheck * op.tolerance_height
    return "retry" if bad else "ok"


def _op_target(st: TrialState, rng, op) -> str | None:
    if st.op_target is None:
        st.op_target = st.target if st.target is not None else _choose_target(st, rng, op)
        if st.op_target is None:
            return "no target in view"
        if st.target is None:
            st.target = st.op_target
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
    """P4 manual: Z mode, lowering the gripper by the HUD's distance readout."""
    if ctx.retry == 0:
        _think(st, op, rng)
    return _op_target(st, rng, op) or _joystick(st, op, rng, "z") or "ok"


def manual_select(mods, st, ctx, rng, op):
    """P3 manual: the operator clicks the target in the image; the tracker takes the detected
    region under the click (Object Identification mode, Fig. 2.7)."""
    _think(st, op, rng)
    if st.op_target is None:
        st.op_target = _choose_target(st, rng, op)
    if st.op_target is None:
        return "no target in view"
    c = st.cell
    col, row, _ = c.project(c.object_position(st.op_target))
    click = (col + rng.normal(0.0, op.px_noise), row + rng.normal(0.0, op.px_noise))
    return _select_at(mods, st, rng, click)


def _nearest_to_centre(cell) -> int | None:
    """The target object whose projection is nearest the image centre (outcome detection only)."""
    best, bd = None, 1e9
    for i in range(cell.scene.n_targets):
        col, row, _ = cell.project(cell.object_position(i))
        d = math.hypot(col - (cell.width - 1) / 2, row - (cell.height - 1) / 2)
        if math.isfinite(d) and d < bd:
            best, bd = i, d
    return best


def _select_at(mods, st: TrialState, rng, click):
    """The tracker takes the detected region under (or nearest to) an image click."""
    c = st.cell
    f, depth, regions = mods.perceive(st, rng, segmentation=True)
    if not regions:
        return ("click selects nothing", PROCESSING_TIME)
    inside = [(r, n) for r, n in regions
              if 0 <= int(round(click[1])) < r.mask.shape[0] and 0 <= int(round(click[0])) < r.mask.shape[1]
              and r.mask[int(round(click[1])), int(round(click[0]))]]
    r, n = inside[0] if inside else min(regions, key=lambda rn: math.hypot(rn[0].centroid[0] - click[0],
                                                                           rn[0].centroid[1] - click[1]))
    st.estimate = mods._estimate_from(st, r, n, depth)
    st.target = judge.object_of_region(f, r.mask)
    if st.target is None or st.target >= c.scene.n_targets:
        return ("wrong object selected", PROCESSING_TIME)
    st.op_target = st.target
    return ("ok", PROCESSING_TIME)


def manual_grasp(mods, st, ctx, rng, op):
    """P5 manual: gripper toggle, wait to see it closed, Z up."""
    if ctx.retry == 0:
        _think(st, op, rng)
    bad = _op_target(st, rng, op)
    if bad:
        return bad
    _close_and_lift(st, close_wait=0.6 + 2 * op.latency, lift_speed=JOY_SPEED)
    return "ok"


_MANUAL = {"P1": manual_xy, "P2": manual_roll, "P3": manual_select, "P4": manual_height, "P5": manual_grasp}
_ = IMAGING_HEIGHT
