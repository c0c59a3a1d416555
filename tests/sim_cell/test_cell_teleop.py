"""Live teleoperation: the control modes and HUD of TeleopCell, driven like a human would from the HUD
only (reticle, detection overlay, distance readouts), with and without a browser."""

from __future__ import annotations

import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

pytest.importorskip("mujoco")
pytest.importorskip("cv2")

from vaplan.sim.cell.teleop import MODES, TeleopCell  # noqa: E402
from vaplan.sim.cell.world import FINGER_LENGTH  # noqa: E402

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
