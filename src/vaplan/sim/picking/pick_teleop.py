"""Live teleoperation of the simulated cell from a browser: the thesis' joystick control modes and HUD.

Control (section 4.1.18): three axis modes -- **XY** (both stick axes move the camera in the image
plane), **Z** (stick y raises/lowers), **roll** (stick x turns the gripper) -- plus a non-acting
**hold** state; the first button cycles XY -> Z -> roll -> hold, the second toggles the gripper.
Keyboard: arrows = stick, ``m`` = mode button, space = gripper button, ``h`` = hold. A gamepad works
through the browser Gamepad API (axes 0/1, buttons 0/1).

HUD (Figs. 2.5, 2.7, 4.16): the wrist-camera image with the fingers in view and the camera's
artefacts (:func:`vaplan.sim.picking.pick_perception.hud_frame`, the same frame the simulated operators
look at), a reticle at the gripper axis, the yaw line (the fingers' closing direction) and the
robot's detected object's grasp axis, distance readouts at the centre and at the left and right
edges (upper quarter, clear of the fingers; from that frame's depth), the AUTONOMOUS/MANUAL indicator and the
control-mode indicator; after a lift the outcome detector's verdict.

A live operator can also be the executive's manual module: ``CellModules(live=session)`` shows
each trial's cell in the session (AUTONOMOUS while a robot module runs), and a manual subtask
waits for the operator to end it (``d`` / button ``done``; ``r`` / ``retry`` is a re-attempt; in
P3 a click on the image selects the object under it).

:class:`TeleopCell` is the logic (no web); :func:`vaplan.web.routers.teleop.router` serves it
over HTTP (the widget, the HUD state and commands).
"""


import base64
import math
import threading
import time
from typing import Any

import numpy as np

from vaplan.sim.picking import pick_judge as judge
from vaplan.sim.picking.pick_operators import JOY_ROLL, JOY_SPEED
from vaplan.sim.picking.pick_perception import hud_frame
from vaplan.sim.picking.pick_state import TrialState
from vaplan.sim.picking.pick_world import CONTROL_DT, Cell, generate_cell_scene

__all__ = ["TeleopCell", "MODES"]

MODES = ("xy", "z", "roll", "hold")
_DONE = {"d": {"button": "done"}, "r": {"button": "retry"}}
#: What the widget binds (the teleop-session protocol, see vaplan.web.routers.teleop): arrows held are
#: the stick, m / space / h the buttons; a gamepad's buttons 0 and 1 are mode and gripper.
CONTROLS = {
    "hold": {"ArrowRight": [0, 1], "ArrowLeft": [0, -1], "ArrowUp": [1, 1], "ArrowDown": [1, -1]},
    "keys": {"m": {"button": "mode"}, " ": {"button": "gripper"}, "h": {"button": "hold"}, **_DONE},
    "pad": [{"button": "mode"}, {"button": "gripper"}], "click": "point",
    "help": "Arrows: stick · m: mode (XY, Z, roll, hold) · space: gripper · h: hold · "
            "d: subtask done · r: re-attempt · click: select the object (P3) · gamepad: axes 0/1, "
            "buttons 0/1",
}


class TeleopCell:
    """One live operator session on a cell (thread-safe)."""

    #: The router's ``POST /command`` keys this session takes.
    inputs = ("axes", "button", "mode", "click")

    def __init__(self, condition: str = "uncluttered", *, seed: int = 0, n_clutter: int | None = None) -> None:
        self.condition = condition
        self.n_clutter = n_clutter
        self._lock = threading.RLock()  # the provider holds it around a robot module, attach included
        self._cancelled: str | None = None
        self.reset(seed)

    @property
    def lock(self) -> threading.RLock:
        return self._lock

    def reset(self, seed: int) -> None:
        with self._lock:
            self.seed = seed
            self.cell = Cell(generate_cell_scene(self.condition, seed=seed, n_clutter=self.n_clutter))
            self.state = TrialState(f"teleop-{seed}", self.cell)
            self.mode = "xy"
            self.axes = (0.0, 0.0)
            self.closed = False
            self.verdict: str | None = None
            self._last = time.monotonic()
            self.subtask: str | None = None
            self.autonomous = False
            self.click: tuple[float, float] | None = None
            self._answer: str | None = None
            self._done = threading.Event()

    # -- a live operator as the executive's manual module (CellModules(live=session)) --
    def attach(self, state: TrialState, *, subtask: str | None, autonomous: bool) -> None:
        """Show (and, for a manual subtask, hand over) the executive's current trial cell."""
        with self._lock:
            if state.cell is not self.cell:
                self.closed = False
                self.mode = "xy"
                self.verdict = None
            self.cell = state.cell
            self.state = state
            self.subtask = subtask
            self.autonomous = autonomous
            self.axes = (0.0, 0.0)
            self._last = time.monotonic()

    def wait_manual(self, timeout: float | None = None) -> tuple[str, tuple[float, float] | None]:
        """Block until the operator ends the subtask: ``("ok", click)`` (button ``done`` or, in P3, a
        click on the image), ``("retry", None)`` (button ``retry``: a re-attempt) or
        ``("timeout", None)``."""
        self._done.clear()
        with self._lock:
            self.autonomous = False
            self.click = None
            self._answer = None
            self._last = time.monotonic()
        if self._cancelled is None and not self._done.wait(timeout):
            return "timeout", None
        self.tick()
        with self._lock:
            ans, click = self._cancelled or self._answer or "ok", self.click
            self._cancelled = None
            self.axes = (0.0, 0.0)
            self.mode = "hold"
            self.cell.command(0.0, 0.0, 0.0, 0.0)
        return ans, click

    def cancel(self, reason: str = "stopped by operator") -> None:
        """End the manual subtask being performed, or else the next one, as a fault (the console's
        stop: it may come while a robot module holds the cell, so it never waits for the lock)."""
        self._cancelled = reason
        self._done.set()

    def clear_cancel(self) -> None:
        """Forget a cancel no manual subtask took (a new run starts)."""
        self._cancelled = None

    # -- inputs -----------------------------------------------------------------------------
    def command(self, *, axes=None, button: str | None = None, mode: str | None = None, live: bool = False,
                click=None) -> None:
        """Stick ``axes`` (x, y in [-1, 1]); ``button`` ``mode`` (cycle) / ``gripper`` / ``hold``.
        ``live``: first advance the simulation to now under the previous input (web use), so a
        stick held for t wall seconds acts for t simulated seconds."""
        if live:
            self.tick()
        with self._lock:
            if axes is not None:
                ax = [max(-1.0, min(1.0, float(a))) for a in axes][:2]
                self.axes = (ax[0], ax[1] if len(ax) > 1 else 0.0)
            if mode is not None:
                if mode not in MODES:
                    raise ValueError(f"unknown mode {mode!r}")
                self.mode = mode
            if button == "mode":
                self.mode = MODES[(MODES.index(self.mode) + 1) % len(MODES)]
            elif button == "hold":
                self.mode = "hold"
            elif button == "gripper":
                self.closed = not self.closed
                self.cell.set_gripper(self.closed)
            elif button in ("done", "retry"):
                self._answer = "ok" if button == "done" else "retry"
                self._done.set()
            if click is not None:
                self.click = (float(click[0]), float(click[1]))
                if self.subtask == "P3":
                    self._answer = "ok"
                    self._done.set()

    # -- simulation -------------------------------------------------------------------------
    def step(self, seconds: float) -> None:
        """Advance ``seconds`` of simulated time under the current stick and mode."""
        c = self.cell
        ax, ay = self.axes
        if seconds <= 0:
            return
        if self.mode == "xy":
            c.command(JOY_SPEED * ax, JOY_SPEED * ay, 0.0, 0.0)
        elif self.mode == "z":
            c.command(0.0, 0.0, JOY_SPEED * ay, 0.0)
        elif self.mode == "roll":
            c.command(0.0, 0.0, 0.0, -JOY_ROLL * ax)
        else:
            c.command(0.0, 0.0, 0.0, 0.0)  # hold: keep the setpoint (no re-anchoring to a sagging pose)
        self._carry = getattr(self, "_carry", 0.0) + seconds
        n = int(self._carry / CONTROL_DT)
        if n:
            self._carry -= n * CONTROL_DT
            c.advance(n)

    def tick(self) -> None:
        with self._lock:
            now = time.monotonic()
            dt = min(0.25, now - self._last)
            self._last = now
            if not self.autonomous:  # an autonomous module steps the cell itself
                self.step(dt)

    def _outcome(self) -> str | None:
        c = self.cell
        lifted = [i for i in range(len(c.scene.objects)) if c.object_position(i)[2] - c.initial_z[i] > judge.LIFT]
        if not lifted:
            return None
        i = lifted[0]
        self.state.target = i
        if i >= c.scene.n_targets:
            return "wrong object"
        return "success" if c.contacts_with(i) else "drop"

    def hud(self, *, image: bool = True) -> dict[str, Any]:
        """The HUD: image (PNG data URL), distances, indicators, the detected object under the reticle."""
        with self._lock:
            c = self.cell
            self._hud_rng = getattr(self, "_hud_rng", None) or np.random.default_rng(self.seed)
            hud = hud_frame(c, self._hud_rng)  # what the operator sees: fingers in view, artefacts
            f = c.frame(segmentation=False)  # the robot's view, for the detection overlay
            h, w = f.depth.shape
            det = None
            try:
                from vaplan.vision import detect

                regions = detect(f.rgb, f.depth)
                if regions:
                    r = min(regions, key=lambda r: math.hypot(r.centroid[0] - (w - 1) / 2, r.centroid[1] - (h - 1) / 2))
                    det = {"x": float(r.centroid[0]), "y": float(r.centroid[1]),
                           "angle": float(r.grasp_angle) if r.elongation >= 1.25 else None,
                           "depth": float(r.depth) if math.isfinite(r.depth) else None}
            except Exception:  # noqa: BLE001 - the HUD shows no detection
                det = None
            collided = judge.bad_contact(self.state) if self.state.target is not None else any(
                k == "table" for _, k in c.collisions)
            out = self._outcome()
            if out is not None:
                self.verdict = out
            elif collided and self.verdict is None:
                self.verdict = "collision"
            state = {
                "mode": self.mode, "autonomous": self.autonomous, "subtask": self.subtask, "gripper": "closed" if self.closed else "open",
                "time": c.time, "width": w, "height": h,
                "distances": hud.readouts(),
                "detection": det, "verdict": self.verdict, "pose": [float(v) for v in c.pose],
                "controls": CONTROLS,
            }
            if image:
                import cv2
                ok, png = cv2.imencode(".png", hud.rgb[:, :, ::-1])
                state["image"] = "data:image/png;base64," + base64.b64encode(png.tobytes()).decode()
            return state

    def status(self) -> dict[str, Any]:
        """The reply to a command."""
        return {"mode": self.mode, "gripper": "closed" if self.closed else "open"}
