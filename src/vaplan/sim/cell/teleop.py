"""Live teleoperation of the simulated cell from a browser: the thesis' joystick control modes and HUD.

Control (section 4.1.18): three axis modes -- **XY** (both stick axes move the camera in the image
plane), **Z** (stick y raises/lowers), **roll** (stick x turns the gripper) -- plus a non-acting
**hold** state; the first button cycles XY -> Z -> roll -> hold, the second toggles the gripper.
Keyboard: arrows = stick, ``m`` = mode button, space = gripper button, ``h`` = hold. A gamepad works
through the browser Gamepad API (axes 0/1, buttons 0/1).

HUD (Figs. 2.5, 2.7, 4.16): the wrist-camera image with the fingers in view and the camera's
artefacts (:func:`vaplan.sim.cell.perception.hud_frame`, the same frame the simulated operators
look at), a reticle at the gripper axis, the yaw line (the fingers' closing direction) and the
robot's detected object's grasp axis, distance readouts at the centre and at the left and right
edges (upper quarter, clear of the fingers; from that frame's depth), the AUTONOMOUS/MANUAL indicator and the
control-mode indicator; after a lift the outcome detector's verdict.

A live operator can also be the executive's manual module: ``CellModules(live=session)`` shows
each trial's cell in the session (AUTONOMOUS while a robot module runs), and a manual subtask
waits for the operator to end it (``d`` / button ``done``; ``r`` / ``retry`` is a re-attempt; in
P3 a click on the image selects the object under it).

:class:`TeleopCell` is the logic (no web); :func:`router` is a FastAPI ``APIRouter`` serving the
widget (``GET /``), the HUD state (``GET /state``: advances the simulation by the wall time since
the last call, at most 0.25 s) and commands (``POST /command``). Mount it into any FastAPI app,
e.g. the console: ``app.include_router(router(), prefix="/cell")``; :func:`create_app` is a
stand-alone app for it.
"""


import base64
import math
import threading
import time
from typing import Any

import numpy as np

from vaplan.sim.cell import outcomes as judge
from vaplan.sim.cell.modules import TrialState
from vaplan.sim.cell.operators import JOY_ROLL, JOY_SPEED
from vaplan.sim.cell.perception import hud_frame
from vaplan.sim.cell.world import CONTROL_DT, Cell, generate_cell_scene

__all__ = ["TeleopCell", "MODES", "router", "create_app", "PAGE"]

MODES = ("xy", "z", "roll", "hold")


class TeleopCell:
    """One live operator session on a cell (thread-safe)."""

    def __init__(self, condition: str = "uncluttered", *, seed: int = 0, n_clutter: int | None = None) -> None:
        self.condition = condition
        self.n_clutter = n_clutter
        self._lock = threading.Lock()
        self.reset(seed)

    @property
    def lock(self) -> threading.Lock:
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

    # -- a live operator as the executive's manual module (vaplan.sim.cell.CellModules(live=...)) --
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
        if not self._done.wait(timeout):
            return "timeout", None
        self.tick()
        with self._lock:
            ans, click = self._answer or "ok", self.click
            self.axes = (0.0, 0.0)
            self.mode = "hold"
            self.cell.command(0.0, 0.0, 0.0, 0.0)
        return ans, click

    def cancel(self, reason: str = "stopped by operator") -> None:
        """End a waiting manual subtask as a fault (the console's stop button)."""
        with self._lock:
            self._answer = reason
            self._done.set()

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
            }
            if image:
                cv2 = __import__("cv2")
                ok, png = cv2.imencode(".png", hud.rgb[:, :, ::-1])
                state["image"] = "data:image/png;base64," + base64.b64encode(png.tobytes()).decode()
            return state


PAGE = """<!doctype html><html><head><meta charset="utf-8"><title>vaplan cell teleop</title>
<style>body{font-family:sans-serif;background:#222;color:#eee} #hud{position:relative;width:640px;height:480px}
#cam,#ov{position:absolute;left:0;top:0;width:640px;height:480px} .ind{display:inline-block;padding:2px 8px;margin:2px;
border:1px solid #888} #modeind{background:#446} #auto{background:#a33}</style></head>
<body data-ready="0"><div id="hud"><img id="cam" alt="wrist camera"><canvas id="ov" width="640" height="480"></canvas></div>
<div><span class="ind" id="auto">MANUAL</span><span class="ind" id="modeind">XY</span>
<span class="ind" id="grip">gripper open</span><span class="ind" id="dist">- / - / -</span>
<span class="ind" id="verdict">-</span></div>
<p>Arrows: stick &middot; m: mode (XY, Z, roll, hold) &middot; space: gripper &middot; h: hold &middot; d: subtask done
&middot; r: re-attempt &middot; click: select the object (P3) &middot; gamepad: axes 0/1, buttons 0/1</p>
<script>
const base = window.VAPLAN_CELL_BASE || location.pathname.replace(/\\/$/, "");
const token = window.VAPLAN_TOKEN || sessionStorage.getItem("vaplan-token");
const auth = token ? {"Authorization": "Bearer " + token} : {};
const keys = {};
let last = {axes: [0, 0]}, padButtons = [false, false];
function post(body) { return fetch(base + "/command", {method: "POST", headers: Object.assign({"content-type": "application/json"}, auth),
  body: JSON.stringify(body)}); }
function stick() {
  let x = (keys.ArrowRight ? 1 : 0) - (keys.ArrowLeft ? 1 : 0), y = (keys.ArrowUp ? 1 : 0) - (keys.ArrowDown ? 1 : 0);
  const pads = navigator.getGamepads ? navigator.getGamepads() : [];
  for (const p of pads) { if (!p) continue;
    if (Math.abs(p.axes[0]) > 0.1) x = p.axes[0]; if (Math.abs(p.axes[1]) > 0.1) y = -p.axes[1];
    [0, 1].forEach(i => { const b = p.buttons[i] && p.buttons[i].pressed;
      if (b && !padButtons[i]) post({button: i === 0 ? "mode" : "gripper"}); padButtons[i] = b; }); }
  return [x, y];
}
document.addEventListener("keydown", e => {
  if (e.key === "m") post({button: "mode"}); else if (e.key === " ") post({button: "gripper"});
  else if (e.key === "h") post({button: "hold"}); else if (e.key === "d") post({button: "done"});
  else if (e.key === "r") post({button: "retry"});
  else if (!keys[e.key]) { keys[e.key] = true; sendStick(); } e.preventDefault(); });
document.addEventListener("keyup", e => { keys[e.key] = false; sendStick(); });
document.getElementById("ov").addEventListener("click", e => { const b = document.body.dataset;
  post({click: [e.offsetX * b.width / 640, e.offsetY * b.height / 480]}); });
function sendStick() { const ax = stick();
  if (ax[0] !== last.axes[0] || ax[1] !== last.axes[1]) { last.axes = ax; post({axes: ax}); } }
function draw(s) {
  const c = document.getElementById("ov").getContext("2d"), k = 640 / s.width;
  c.clearRect(0, 0, 640, 480); c.strokeStyle = "#0f0"; c.lineWidth = 2;
  c.beginPath(); c.arc(320, 240, 12, 0, 2 * Math.PI); c.moveTo(300, 240); c.lineTo(340, 240);
  c.moveTo(320, 220); c.lineTo(320, 260); c.stroke();
  c.strokeStyle = "#ff0"; c.beginPath(); c.moveTo(220, 240); c.lineTo(420, 240); c.stroke();   // yaw line
  const d = s.detection;
  if (d) { c.strokeStyle = "#0ff"; c.beginPath(); c.arc(d.x * k, d.y * k, 6, 0, 2 * Math.PI); c.stroke();
    if (d.angle !== null) { const dx = 60 * Math.cos(d.angle), dy = 60 * Math.sin(d.angle);
      c.beginPath(); c.moveTo(d.x * k - dx, d.y * k - dy); c.lineTo(d.x * k + dx, d.y * k + dy); c.stroke(); } }
}
async function loop() {
  sendStick();
  let s;
  try { const r = await fetch(base + "/state", {headers: auth}); if (!r.ok) throw new Error(r.status); s = await r.json(); }
  catch (e) { setTimeout(loop, 500); return; }
  document.getElementById("cam").src = s.image; draw(s);
  const fmt = v => v === null ? "-" : (100 * v).toFixed(1) + " cm";
  document.getElementById("modeind").textContent = s.mode.toUpperCase();
  document.getElementById("auto").textContent = (s.autonomous ? "AUTONOMOUS" : "MANUAL") + (s.subtask ? " " + s.subtask : "");
  document.getElementById("grip").textContent = "gripper " + s.gripper;
  document.getElementById("dist").textContent = fmt(s.distances.left) + " / " + fmt(s.distances.center) + " / " + fmt(s.distances.right);
  document.getElementById("verdict").textContent = s.verdict || "-";
  const b = document.body; b.dataset.mode = s.mode; b.dataset.gripper = s.gripper;
  b.dataset.center = s.distances.center; b.dataset.left = s.distances.left; b.dataset.right = s.distances.right;
  b.dataset.verdict = s.verdict || "";
  b.dataset.detection = s.detection ? JSON.stringify(s.detection) : ""; b.dataset.width = s.width;
  b.dataset.height = s.height; b.dataset.ready = "1";
  setTimeout(loop, 60);
}
loop();
</script></body></html>"""


def router(session: TeleopCell | None = None, **options):
    """A FastAPI ``APIRouter`` with the teleop widget (``/``), ``/state`` and ``/command``."""
    from vaplan.errors import require

    require("fastapi", "web")
    import asyncio
    from concurrent.futures import ThreadPoolExecutor

    from fastapi import APIRouter, HTTPException, Request
    from fastapi.responses import HTMLResponse

    sess = session if session is not None else TeleopCell(**options)
    r = APIRouter()
    sim_thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="vaplan-teleop")  # one GL context

    async def run_in_threadpool(fn):
        return await asyncio.get_running_loop().run_in_executor(sim_thread, fn)

    @r.get("/", response_class=HTMLResponse)
    async def page():
        return PAGE

    @r.get("/state")
    async def state():
        def work():
            sess.tick()
            return sess.hud()

        return await run_in_threadpool(work)

    @r.post("/command")
    async def command(request: Request):
        body = await request.json()
        if not isinstance(body, dict):
            raise HTTPException(400, "expected a JSON object")
        def work():
            if "reset" in body:
                sess.reset(int(body["reset"]))
            sess.command(axes=body.get("axes"), button=body.get("button"), mode=body.get("mode"), live=True,
                         click=body.get("click"))

        try:
            await run_in_threadpool(work)
        except (TypeError, ValueError) as exc:
            raise HTTPException(400, str(exc)) from None
        return {"mode": sess.mode, "gripper": "closed" if sess.closed else "open"}

    r.session = sess  # type: ignore[attr-defined]
    return r


def create_app(session: TeleopCell | None = None, **options):
    """A stand-alone FastAPI app serving :func:`router` at ``/``."""
    from fastapi import FastAPI

    app = FastAPI(title="vaplan cell teleop")
    rt = router(session, **options)
    app.include_router(rt)
    app.state.session = rt.session
    return app
