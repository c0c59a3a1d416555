"""Live teleoperation: the control modes and HUD of TeleopCell, driven like a human would from the HUD
only (reticle, detection overlay, distance readouts), with and without a browser."""

from __future__ import annotations

import math

from support import require_module

require_module("mujoco")
require_module("cv2")

from vaplan.sim.picking.pick_teleop import MODES, TeleopCell  # noqa: E402
from vaplan.sim.picking.pick_world import FINGER_LENGTH  # noqa: E402

SEED = 7


class HudPilot:
    """A scripted human: reads the HUD, decides a stick deflection for the current phase."""

    def __init__(self, xy_tol: float = 1.5):
        self.xy_tol = xy_tol
        self.phase = "xy"
        self.roll_sign = 1.0
        self.prev_angle = None

    def decide(self, hud):
        """(phase, axes) for this HUD; phases xy -> roll -> z -> grasp -> lift -> done."""
        d = hud["detection"]
        w, h = hud["width"], hud["height"]
        if self.phase == "xy":
            if d is None:
                return "xy", (0.0, 0.0)
            ex, ey = d["x"] - (w - 1) / 2, -(d["y"] - (h - 1) / 2)
            if math.hypot(ex, ey) < self.xy_tol:
                self.phase = "roll"
                return "roll", (0.0, 0.0)
            return "xy", (max(-1, min(1, ex / 25)), max(-1, min(1, ey / 25)))
        if self.phase == "roll":
            a = None if d is None else d["angle"]
            if a is None or abs(a) < math.radians(3):
                self.phase = "z"
                return "z", (0.0, 0.0)
            if self.prev_angle is not None and abs(a) > abs(self.prev_angle) + math.radians(1):
                self.roll_sign = -self.roll_sign
            self.prev_angle = a
            return "roll", (self.roll_sign * max(-1, min(1, a / math.radians(25))), 0.0)
        if self.phase == "z":
            dist = hud["distances"]
            table = max(v for v in (dist["left"], dist["right"]) if v is not None)
            top = dist["center"]
            togo = (table - FINGER_LENGTH) - 0.25 * (table - top)
            if togo < 0.003:
                self.phase = "grasp"
                return "grasp", (0.0, 0.0)
            return "z", (0.0, -max(0.15, min(1.0, togo / 0.05)))
        return self.phase, (0.0, 0.0)


def test_modes_cycle_and_gripper_toggles():
    s = TeleopCell(seed=SEED, n_clutter=0)
    seen = [s.mode]
    for _ in range(4):
        s.command(button="mode")
        seen.append(s.mode)
    assert seen == [*MODES, "xy"]
    s.command(button="gripper")
    assert s.closed
    s.command(button="hold")
    z0 = s.cell.pose.copy()
    s.command(axes=(1, 1))
    s.step(0.5)
    assert abs(s.cell.pose - z0).max() < 1e-3  # hold: the arm does not act
    hud = s.hud()
    assert hud["autonomous"] is False and hud["mode"] == "hold" and hud["image"].startswith("data:image/png")
    assert abs(hud["distances"]["left"] - s.cell.pose[2]) < 0.05  # the table at the image edge


def test_hud_driven_pick_succeeds_without_a_browser():
    s = TeleopCell(seed=SEED, n_clutter=0)
    pilot = HudPilot()
    for _ in range(600):
        hud = s.hud(image=False)
        phase, axes = pilot.decide(hud)
        if phase == "grasp":
            break
        s.command(mode=phase if phase in MODES else None, axes=axes)
        s.step(0.1)
    assert pilot.phase == "grasp"
    s.command(axes=(0, 0), button="gripper")
    s.step(0.8)
    s.command(mode="z", axes=(0, 1))
    s.step(1.2)
    s.command(mode="hold")
    s.step(0.5)
    assert s.hud(image=False)["verdict"] == "success"


def test_live_operator_is_the_executives_manual_module():
    """An executive trial (all manual) whose manual modules wait for the live session; a scripted
    human drives the session from its HUD and ends each subtask with the done button."""
    import threading
    import time

    from vaplan.runtime import Executive, FixedPlan, MemoryRecorder
    from vaplan.sim.picking import skeleton
    from vaplan.sim.picking.pick_modules import CellModules
    from vaplan.sim.picking.pick_world import generate_cell_scene

    session = TeleopCell(seed=SEED, n_clutter=0)
    mods = CellModules("uncluttered", live=session, live_timeout=90.0,
                       scenes=lambda tid: generate_cell_scene("uncluttered", seed=SEED, n_clutter=0))
    rec = MemoryRecorder()
    ex = Executive(skeleton(), FixedPlan(()), modules=mods, recorder=rec)
    box = {}
    th = threading.Thread(target=lambda: box.setdefault("r", ex.run_trial(trial_id="live-1")), daemon=True)
    th.start()
    pilot = HudPilot()
    phases = {"P1": "xy", "P2": "roll", "P4": "z"}

    def wait(seconds):  # the console's HUD polling ticks the simulation in real time
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            time.sleep(0.05)
            session.tick()

    deadline = time.monotonic() + 100
    done_subtasks = []
    while th.is_alive() and time.monotonic() < deadline:
        time.sleep(0.05)
        session.tick()
        hud = session.hud(image=False)
        sub = hud["subtask"]
        if sub is None or hud["autonomous"] or (done_subtasks and done_subtasks[-1] == sub and session.mode == "hold"):
            continue
        if sub == "P5":
            session.command(button="gripper", live=True)
            wait(0.9)
            session.command(mode="z", axes=(0, 1), live=True)
            wait(1.3)
            session.command(mode="hold", axes=(0, 0), live=True)
            wait(0.3)
            session.command(button="done", live=True)
            done_subtasks.append(sub)
            continue
        pilot.phase = phases[sub]
        phase, axes = pilot.decide(hud)
        if phase != phases[sub]:  # the pilot judged this subtask finished
            session.command(axes=(0, 0), button="done", live=True)
            done_subtasks.append(sub)
            continue
        session.command(mode=phase, axes=axes, live=True)
    th.join(5)
    assert box["r"].result == "success", [(e["subtask"], e["result"], e["reason"]) for e in rec.events]
    assert [e["subtask"] for e in rec.events if e["subtask"]] == ["P1", "P2", "P4", "P5"]
    assert all(e["mode"] == "manual" and e["end"] - e["start"] > 0.2 for e in rec.events if e["subtask"])


def test_stop_never_waits_for_the_cell_and_ends_the_next_manual_subtask():
    """The console's stop may come while a robot module holds the cell: it returns at once, and the
    next manual subtask of the run ends with its reason; a new run forgets it."""
    import threading

    s = TeleopCell(seed=SEED)
    with s.lock:  # a robot module holds the cell: a cancel that waited for it would never return
        worker = threading.Thread(target=s.cancel, args=("stopped by operator",))
        worker.start()
        worker.join(30.0)
        assert not worker.is_alive()
    assert s.wait_manual(timeout=5.0) == ("stopped by operator", None)
    assert s.wait_manual(timeout=0.05) == ("timeout", None)  # taken once
    s.cancel("stopped by operator")
    s.clear_cancel()
    assert s.wait_manual(timeout=0.05) == ("timeout", None)
