"""Live teleoperation of the disinfection cell from a browser: a person does P1-P7's manual modules.

:class:`TeleopDoor` is one live operator's session (no web; :func:`vaplan.web.routers.teleop.router`
serves it, the same router and widget as the picking cell's :class:`~vaplan.sim.picking.pick_teleop.TeleopCell`).
The person sees the HUD the simulated operators decide from (:mod:`vaplan.sim.disinfection.door_operators`):
the mast camera's RGB frame with its depth artefacts, the left/centre/right distance readouts
(Fig. 4.16), and per subtask the system's overlay; they get the controls those operators use:

====  ==========================================  =============================================
P1    click the handle on the image                the click becomes a point from the depth under it
P2    base: arrows forward/back and sideways,      until the left and right readouts agree and the
      ``q`` / ``e`` turn                           centre shows the stand-off
P3    base (as P2); a click marks the handle       the handle on the HUD's centre line
P4    two clicks: the handle's box corners;        the box becomes the kinematic bounds; naming the
      ``l`` / ``k`` / ``b`` names the model        model too is the manual P4 -> P6 path
P5    ``l`` / ``k`` / ``b``: lever, knob, bar       the coverage model
P6    arm: arrows left/right and up/down,          the tool reticle onto the start marker, the
      ``w`` / ``s`` towards / away from the door   range readout at 0; the tool keeps aiming at
                                                   the bounds' centre (Fig. 4.8)
P7    space: spray on/off; hold the up arrow to    the nozzle along the bounded coverage loop; the
      move along the coverage loop                 HUD shows the coverage %
P6    assisted (mode ``assisted``): click the      the robot moves the bounds to the mark and
      coverage start, the handle's left end        servos the nozzle to the coverage start
      half-way up                                  (:mod:`~vaplan.sim.disinfection.door_assisted`)
====  ==========================================  =============================================

Every subtask ends with ``d`` (done) or ``r`` (a re-attempt); P1 ends on its click and P5 on the
choice; a gamepad's stick is the arrows' axes, its buttons 0 and 1 done and re-attempt (P7: spray and
done). A collision ends the subtask as that fault, as it does for a simulated operator. The
simulated time is the person's wall time: the HUD polling advances the physics in real time
(:meth:`TeleopDoor.tick`, at most 0.25 s per call).

``DoorModules(live=session)`` (:class:`~vaplan.sim.disinfection.door_modules.DoorModules`) has the manual
modules answered in the session; every module runs holding the session's lock (the autonomous ones
and the judge act on the physics the HUD renders), released while a person performs one.
"""

from __future__ import annotations

import base64
import math
import threading
import time
from typing import Any

import numpy as np

from vaplan._checks import check_choice
from vaplan.control import V_LIM
from vaplan.sim.disinfection import door_perception as vis
from vaplan.sim.disinfection.coverage import coverage_path
from vaplan.sim.disinfection.door_judge import JUDGE, Judge
from vaplan.sim.disinfection.door_motion import JOY_ARM, JOY_BASE, JOY_YAW
from vaplan.sim.disinfection.door_operators import click_to_world
from vaplan.sim.disinfection.door_state import TrialState
from vaplan.sim.disinfection.door_world import (
    CAMERA_STANDOFF,
    CONTROL_DT,
    DOOR_X,
    HANDLE_TYPES,
    SPRAY_STANDOFF,
    DoorCell,
    DoorFrame,
    generate_door_scene,
)

__all__ = ["TeleopDoor", "CONTROLS", "PATH_SPEED"]

#: Nozzle speed along the coverage loop at full deflection (m/s): the autonomous P7's 6 cm/s.
PATH_SPEED = 0.06

_DONE = {"d": {"button": "done"}, "r": {"button": "retry"}}
_BASE = {"ArrowUp": [0, 1], "ArrowDown": [0, -1], "ArrowLeft": [1, 1], "ArrowRight": [1, -1], "q": [2, 1],
         "e": [2, -1]}
_ARM = {"w": [0, 1], "s": [0, -1], "ArrowLeft": [1, 1], "ArrowRight": [1, -1], "ArrowUp": [2, 1],
        "ArrowDown": [2, -1]}
_MODEL_KEYS = {t[0]: {"choice": t} for t in HANDLE_TYPES}
#: Per subtask, what the widget binds (``hold``: keys held as axis deflections ``[axis, sign]``;
#: ``keys``: key -> command; ``click``: ``"point"`` or ``"box"`` on the image) and its help line.
CONTROLS: dict[str | None, dict[str, Any]] = {
    None: {"hold": _BASE, "keys": {}, "click": None, "help": "arrows: drive forward/back and sideways; q / e: turn"},
    "P1": {"hold": {}, "keys": _DONE, "click": "point", "help": "click the door handle; r: re-attempt"},
    "P2": {"hold": _BASE, "keys": _DONE, "click": None,
           "help": "arrows: drive forward/back and sideways; q / e: turn; align: left = right readout, centre "
                   "at the stand-off; d: done; r: re-attempt"},
    "P3": {"hold": _BASE, "keys": _DONE, "click": "point",
           "help": "arrows: drive; bring the handle onto the centre line; click: mark the handle; d: done"},
    "P4": {"hold": {}, "keys": {**_DONE, **_MODEL_KEYS}, "click": "box",
           "help": "click two opposite corners of the handle; l / k / b: name it lever / knob / bar (optional); "
                   "d: done"},
    "P5": {"hold": {}, "keys": {**_DONE, **_MODEL_KEYS}, "click": None, "help": "l / k / b: lever / knob / bar"},
    "P6": {"hold": _ARM, "keys": _DONE, "click": None,
           "help": "arrows: nozzle left/right, up/down; w / s: towards / away from the door; onto the start marker, "
                   "range 0; d: done"},
    "P7": {"hold": {"ArrowUp": [0, 1]}, "keys": {**_DONE, " ": {"button": "spray"}}, "click": None,
           "help": "space: spray on/off; hold the up arrow: along the coverage loop; d: done"},
    # the assisted P6 (mode ``assisted``, door_assisted.py): a click, then the robot servos
    "P6/assisted": {"hold": {}, "keys": _DONE, "click": "point",
                    "help": "click where the coverage starts: the handle's left end, half-way up; the robot "
                            "servos the nozzle there; r: re-attempt"},
}
for _sub, _c in CONTROLS.items():  # a gamepad's buttons 0 and 1 (its stick is the arrows' axes)
    _c["pad"] = [{"button": "spray"}, _DONE["d"]] if _sub == "P7" else [_DONE["d"], _DONE["r"]]
#: The command keys this session takes (the router passes these and nothing else).
INPUTS = ("axes", "button", "click", "box", "choice")


class _Loop:
    """A set point advancing along the coverage polyline, tracked like
    :func:`~vaplan.sim.disinfection.door_motion.follow` (feed-forward plus the Eq. 4.25 near-region gain),
    one control period at a time so a person's joystick can move, pause and resume it."""

    def __init__(self, pos: np.ndarray, aims: np.ndarray) -> None:
        self.pos, self.aims = pos, aims
        self.seg = np.linalg.norm(np.diff(pos, axis=0), axis=1)
        self.cum = np.concatenate([[0.0], np.cumsum(self.seg)])
        self.total = float(self.cum[-1])
        self.s = 0.0

    def period(self, c: DoorCell, ds: float) -> None:
        """Advance the set point by ``ds`` metres and command one period."""
        self.s = min(self.total, self.s + ds)
        i = int(np.clip(np.searchsorted(self.cum, self.s, side="right") - 1, 0, len(self.seg) - 1))
        f = 0.0 if self.seg[i] == 0 else (self.s - self.cum[i]) / self.seg[i]
        goal = self.pos[i] + f * (self.pos[i + 1] - self.pos[i])
        aim = self.aims[i] + f * (self.aims[i + 1] - self.aims[i])
        d = self.pos[i + 1] - self.pos[i]
        ff = d / max(float(np.linalg.norm(d)), 1e-9) * ds / CONTROL_DT
        yaw = c.base_pose[2]
        cz, sz = math.cos(yaw), math.sin(yaw)
        ff_b = np.array([cz * ff[0] + sz * ff[1], -sz * ff[0] + cz * ff[1], ff[2]])
        e = c.to_base(goal) - c.to_base(c.nozzle)
        c.reach(ff_b + V_LIM * 5.0 * e, aim)


class TeleopDoor:
    """One live operator session on the disinfection cell (thread-safe).

    Parameters
    ----------
    seed : int
        Layout of the stand-alone cell shown before an executive attaches a trial's cell.
    scene : DoorScene, optional
        That cell's layout instead (tests: an easy scene).
    """

    #: The router's ``POST /command`` keys this session takes.
    inputs = INPUTS

    def __init__(self, *, seed: int = 0, scene=None, width: int = 320, height: int = 240,
                 realistic: bool = True) -> None:
        self._scene = scene
        self.realistic = realistic
        self.size = (width, height)
        self._lock = threading.RLock()
        self._changed = threading.Condition(self._lock)
        self._renderer = None
        self._rendered_model = None
        self._cancelled: str | None = None
        self.reset(seed)

    @property
    def lock(self) -> threading.RLock:
        return self._lock

    @property
    def cell(self) -> DoorCell:
        return self.state.cell

    def reset(self, seed: int) -> None:
        """A fresh stand-alone cell of layout ``seed`` (no trial attached)."""
        with self._lock:
            sc = self._scene if self._scene is not None else generate_door_scene(seed=seed)
            w, h = self.size
            self.seed = seed
            self.state = TrialState(f"teleop-{seed}", DoorCell(sc, width=w, height=h, seed=seed,
                                                               realistic=self.realistic))
            self.subtask: str | None = None
            self.autonomous = False
            self._fresh()

    def _fresh(self) -> None:
        self.axes = (0.0, 0.0, 0.0)
        self.spraying = False
        self.corner: tuple[float, float] | None = None
        self.mark: tuple[float, float] | None = None  # an assisted P6's click
        self.loop: _Loop | None = None
        self._answer: str | None = None
        self._frame: DoorFrame | None = None
        self._last = time.monotonic()
        self._carry = 0.0

    # -- the executive's side ---------------------------------------------------------------
    def attach(self, state: TrialState, *, subtask: str | None, autonomous: bool) -> None:
        """Show (and, for a manual subtask, hand over) the executive's current trial cell."""
        with self._lock:
            self.state = state
            self.subtask = subtask
            self.autonomous = autonomous
            self._fresh()
            if subtask == "P7" and state.centre is not None and state.half is not None:
                self.loop = _Loop(*coverage_path(state.centre, state.half, state.model or "knob",
                                                 standoff=SPRAY_STANDOFF))

    def perform(self, state: TrialState, sub: str, *, timeout: float | None = None) -> tuple[str, float]:
        """Hand subtask ``sub`` of ``state`` to the person and wait until they end it: ``("ok", 0)``,
        ``("retry", 0)`` or a fault reason (a collision, ``"operator timed out"``, the console's
        stop). The time is the simulated time the HUD polling advanced meanwhile."""
        with self._changed:
            self.attach(state, subtask=sub, autonomous=False)
            if sub == "P4":
                state.model = None  # named while bounding, or left to P5 (the successor follows it)
            if sub in ("P6", "P7", "P6/assisted") and Judge.start_point(state) is None:
                self.autonomous = True
                return "no coverage plan", 0.0
            deadline = None if timeout is None else time.monotonic() + timeout
            while self._answer is None and self._cancelled is None:
                left = 0.25 if deadline is None else min(0.25, deadline - time.monotonic())
                if left <= 0:
                    break
                self._changed.wait(left)  # in slices: a cancel may not get the lock to notify
            self.autonomous = True  # the robot's turn: the HUD polling no longer steps the physics
            self.axes = (0.0, 0.0, 0.0)
            self.spraying = self.cell.spraying = False
            self.cell.hold()
            ans, self._cancelled = self._cancelled or self._answer, None
            if ans is None:
                return "operator timed out", 0.0
            if ans == "ok":
                missing = {"P1": state.target is None, "P4": state.centre is None, "P5": state.model is None}
                if missing.get(sub):
                    return {"P1": "no handle marked", "P4": "no bounds marked", "P5": "no coverage model"}[sub], 0.0
            return ans, 0.0

    def cancel(self, reason: str = "stopped by operator") -> None:
        """End the manual subtask being performed, or else the next one, as a fault (the console's
        stop: it may come while a robot module holds the cell, so it never waits for the lock)."""
        self._cancelled = reason
        if self._lock.acquire(blocking=False):
            try:
                self._changed.notify_all()
            finally:
                self._lock.release()

    def clear_cancel(self) -> None:
        """Forget a cancel no manual subtask took (a new run starts)."""
        self._cancelled = None

    def _end(self, answer: str) -> None:
        """End the subtask being performed (nothing to end on the stand-alone cell)."""
        if self.subtask is None:
            return
        self._answer = answer
        self._changed.notify_all()

    # -- inputs -----------------------------------------------------------------------------
    def command(self, *, axes=None, button: str | None = None, click=None, box=None, choice: str | None = None,
                live: bool = False) -> None:
        """The person's input: stick ``axes`` (up to three in [-1, 1]; their meaning per subtask in
        :data:`CONTROLS`), ``button`` ``done`` / ``retry`` / ``spray`` / ``hold``, an image ``click``
        ``(col, row)``, a ``box`` ``(col0, row0, col1, row1)``, a model ``choice``. ``live``: first
        advance the simulation to now under the previous input (web use)."""
        if live:
            self.tick()
        if not self._lock.acquire(timeout=0.2):
            return  # a robot module has the cell: the input is for nothing
        try:
            self._command(axes, button, click, box, choice)
        finally:
            self._lock.release()

    def _command(self, axes, button, click, box, choice) -> None:
        st, sub = self.state, self.subtask
        if axes is not None:
            ax = [max(-1.0, min(1.0, float(a))) for a in list(axes)[:3]]
            self.axes = tuple(ax + [0.0] * (3 - len(ax)))  # type: ignore[assignment]
        if choice is not None:
            check_choice(choice, "choice", HANDLE_TYPES, error=ValueError)
            st.model = choice
            if sub == "P5":
                self._end("ok")
        if click is not None:
            col, row = (float(v) for v in click)
            if sub == "P4":
                if self.corner is None:
                    self.corner = (col, row)
                else:
                    box, self.corner = (*self.corner, col, row), None
            elif sub == "P6/assisted":
                self.mark = (col, row)
                self._end("ok")
            elif sub in ("P1", "P3", None):
                p = click_to_world(st, col, row)
                if p is not None:
                    st.target = p
                    if sub == "P1":
                        self._end("ok")
        if box is not None:
            self._bounds(*(float(v) for v in box))
        if button in ("done", "retry"):
            self._end("ok" if button == "done" else "retry")
        elif button == "spray":
            self.spraying = not self.spraying
        elif button == "hold":
            self.axes = (0.0, 0.0, 0.0)
        elif button is not None:
            raise ValueError(f"unknown button {button!r}")

    def _bounds(self, c0: float, r0: float, c1: float, r1: float) -> None:
        """The box's centre and extent on the door, as the system turns a manual P4's two clicks
        into kinematic bounds (the simulated operator's :func:`~vaplan.sim.disinfection.door_manual.manual_bounds`)."""
        st, f = self.state, self._seen()
        p = click_to_world(st, (c0 + c1) / 2, (r0 + r1) / 2)
        if p is None:
            raise ValueError("the box's centre has no depth: mark the handle")
        depth = float(st.cell.to_base(p)[0] - 0.09)
        st.centre = p
        st.half = np.array([0.012, max(abs(c1 - c0) / 2 / f.focal * depth, 0.008),
                            max(abs(r1 - r0) / 2 / f.focal * depth, 0.008)])

    # -- simulation -------------------------------------------------------------------------
    def step(self, seconds: float) -> None:
        """Advance ``seconds`` of simulated time under the current input (call holding the lock)."""
        if seconds <= 0:
            return
        c, sub = self.cell, self.subtask
        a0, a1, a2 = self.axes
        self._carry += seconds
        n = int(self._carry / CONTROL_DT)
        self._carry -= n * CONTROL_DT
        if sub in (None, "P2", "P3"):
            c.drive(JOY_BASE * a0, JOY_BASE * a1, JOY_YAW * a2)
        elif sub == "P6":
            c.reach((JOY_ARM * a0, JOY_ARM * a1, JOY_ARM * a2), self.state.centre)
        else:
            c.hold()
        for _ in range(n):
            if sub == "P7" and self.loop is not None:
                c.spraying = self.spraying
                self.loop.period(c, PATH_SPEED * max(0.0, a0) * CONTROL_DT)
            c.advance(1)
            if c.collisions and sub is not None:
                c.hold()
                self.spraying = c.spraying = False
                self._end(JUDGE.collision(self.state))
                break

    def tick(self, *, paused: bool = False) -> None:
        """Step the physics by the wall time since the last tick (at most 0.25 s) while a person has it
        (nothing while a robot module holds the cell); ``paused`` (the robot holds): that time passes
        unsimulated."""
        if not self._lock.acquire(blocking=False):
            return
        try:
            now = time.monotonic()
            dt = min(0.25, now - self._last)
            self._last = now
            if not paused and not self.autonomous and self._answer is None:
                self.step(dt)
        finally:
            self._lock.release()

    # -- the HUD ----------------------------------------------------------------------------
    def _render(self) -> DoorFrame:
        """The mast camera with the sensor's artefacts, rendered by this session's own renderer (the
        web's thread; the executive's modules render in theirs)."""
        c = self.cell
        mj = c.mujoco
        if self._rendered_model is not c.model:
            if self._renderer is not None:
                self._renderer.close()
            self._renderer = mj.Renderer(c.model, c.height, c.width)
            self._rendered_model = c.model
        self._frame = c.frame(self._renderer)
        return self._frame

    def _seen(self) -> DoorFrame:
        """The frame the person is looking at (the last HUD frame)."""
        return self._frame if self._frame is not None else self._render()

    def _pixel(self, p) -> list[float] | None:
        if p is None:
            return None
        col, row, z = self.cell.project(p)
        return [float(col), float(row)] if z > 0 and math.isfinite(col) else None

    def hud(self, *, image: bool = True) -> dict[str, Any]:
        """The HUD: image (PNG data URL), distance readouts, the subtask's overlay marks, readouts and
        controls. While a robot module holds the cell it is the last HUD, marked ``autonomous``."""
        if not self._lock.acquire(timeout=0.2):
            last = dict(getattr(self, "_last_hud", None) or {"width": self.size[0], "height": self.size[1]})
            last.update(autonomous=True, subtask=self.subtask)
            return last
        try:
            return self._hud(image)
        finally:
            self._lock.release()

    def _hud(self, image: bool) -> dict[str, Any]:
        c, st, sub = self.cell, self.state, self.subtask
        f = self._render()
        left, centre, right = (None if not math.isfinite(v) else float(v) for v in vis.hud_distances(f.depth))
        marks: list[dict[str, Any]] = []
        readouts: list[str] = []
        tgt = self._pixel(st.target)
        if tgt is not None:
            marks.append({"kind": "point", "at": tgt, "label": "handle"})
        if sub in ("P2", "P3", None):
            readouts.append(f"stand-off {100 * CAMERA_STANDOFF:.0f} cm")
        if sub == "P3":
            marks.append({"kind": "vline", "at": [(c.width - 1) / 2, 0.0]})
        if self.corner is not None:
            marks.append({"kind": "point", "at": list(self.corner), "label": "corner"})
        if st.centre is not None and st.half is not None:
            a = self._pixel(st.centre + np.array([0.0, st.half[1], st.half[2]]))
            b = self._pixel(st.centre - np.array([0.0, st.half[1], st.half[2]]))
            if a is not None and b is not None:
                marks.append({"kind": "box", "at": [*a, *b], "label": "bounds"})
        if st.model is not None:
            readouts.append(f"model {st.model}")
        start = Judge.start_point(st) if sub in ("P6", "P7", "P6/assisted") else None
        if sub == "P6/assisted" and start is not None and self._pixel(start) is not None:
            marks.append({"kind": "target", "at": self._pixel(start), "label": "planned start"})
        if sub == "P6" and start is not None:
            at = self._pixel(start)
            if at is not None:
                marks.append({"kind": "target", "at": at, "label": "start"})
            tip = self._pixel(c.nozzle)  # the tool reticle, drawn from the arm's kinematics
            if tip is not None:
                marks.append({"kind": "point", "at": tip, "label": "tool"})
            rng_err = c.to_base(start)[0] - c.to_base(c.nozzle)[0]
            readouts.append(f"range {100 * rng_err:+.1f} cm")
        coverage = None
        if sub == "P7":
            coverage = float(c.dose.coverage())
            readouts.append(f"coverage {100 * coverage:.1f} %")
            if self.loop is not None:
                readouts.append(f"loop {100 * self.loop.s / max(self.loop.total, 1e-9):.0f} %")
            readouts.append("spray ON" if self.spraying else "spray off")
        x, y, yaw = c.base_pose
        state = {
            "cell": "disinfection", "autonomous": self.autonomous, "subtask": sub, "mode": _mode_of(sub),
            "time": c.time, "width": c.width, "height": c.height,
            "distances": {"left": left, "center": centre, "right": right},
            "marks": marks, "readouts": readouts, "coverage": coverage, "spray": self.spraying,
            "verdict": JUDGE.collision(st), "controls": CONTROLS.get(sub, CONTROLS[None]),
            "base": [float(x), float(y), float(yaw)], "door_distance": float(DOOR_X - x),
            "nozzle": [float(v) for v in c.nozzle],
        }
        if image:
            import cv2
            ok, png = cv2.imencode(".png", f.rgb[:, :, ::-1])
            state["image"] = "data:image/png;base64," + base64.b64encode(png.tobytes()).decode()
        self._last_hud = state
        return state

    def status(self) -> dict[str, Any]:
        """The reply to a command."""
        return {"subtask": self.subtask, "mode": _mode_of(self.subtask), "spray": self.spraying}

    def close(self) -> None:
        """Free the HUD's renderer (from the thread that renders the HUD: a GL context is that thread's)."""
        with self._lock:
            if self._renderer is not None:
                self._renderer.close()
                self._renderer = None
                self._rendered_model = None


def _mode_of(sub: str | None) -> str:
    """What the person's stick moves in ``sub``."""
    return {"P2": "base", "P3": "base", "P6": "arm", "P7": "loop", None: "base"}.get(sub, "image")
