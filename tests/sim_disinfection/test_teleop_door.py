"""The disinfection cell's live teleop session (TeleopDoor) on an easy scene: commands move the base and
the arm in the physics, and a scripted person reading the HUD completes manual modules (P1 click,
P2 drive, P3 the handle onto the centre line and a re-mark, P4 box, P5 choice, P6 the tool reticle onto the
start marker, P7 spray along the loop with the coverage on the HUD)."""

from __future__ import annotations

import math
import threading
from dataclasses import replace

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from support import require_module, wait_until  # noqa: E402

require_module("mujoco")
require_module("cv2")
require_module("scipy")

from vaplan.sim.disinfection.door_autonomous import AUTONOMOUS  # noqa: E402
from vaplan.sim.disinfection.door_judge import JUDGE, Judge  # noqa: E402
from vaplan.sim.disinfection.door_modules import DoorModules  # noqa: E402
from vaplan.sim.disinfection.door_operators import patches  # noqa: E402
from vaplan.sim.disinfection.door_teleop import CONTROLS, TeleopDoor  # noqa: E402
from vaplan.sim.disinfection.door_world import (  # noqa: E402
    CAMERA_STANDOFF,  # noqa: E402
    DOOR_X,
    generate_door_scene,
)

pytestmark = [pytest.mark.timeout(240)]


def _easy(kind="lever", distance=1.6):
    sc = generate_door_scene(kind, seed=4).clean()  # a clean door, a calibrated robot
    return replace(sc, start=(DOOR_X - distance, 0.0, 0.0), handle_y=0.0)  # straight in front of the handle


def _drive(s: TeleopDoor, seconds: float) -> None:
    with s.lock:
        s.step(seconds)


class _Manual:
    """``session.perform(state, sub)`` in a thread, as the executive calls it; ``result`` when done."""

    def __init__(self, s: TeleopDoor, sub: str) -> None:
        self.result = None
        self.thread = threading.Thread(target=self._run, args=(s, sub), daemon=True)
        self.thread.start()
        wait_until(lambda: s.subtask == sub and not s.autonomous, what=f"{sub} handed to the person")

    def _run(self, s, sub):
        self.result = s.perform(s.state, sub, timeout=60)

    def join(self):
        self.thread.join(30)
        assert not self.thread.is_alive(), "the manual module did not end"
        return self.result


def test_stick_moves_the_base_and_the_arm_in_the_physics():
    s = TeleopDoor(scene=_easy())
    hud = s.hud()
    assert hud["image"].startswith("data:image/png") and hud["controls"] == CONTROLS[None]
    assert hud["subtask"] is None and hud["autonomous"] is False
    x0, y0, yaw0 = s.cell.base_pose
    s.command(axes=(1, 0, 0))
    _drive(s, 1.0)
    x1, y1, _ = s.cell.base_pose
    assert 0.15 < x1 - x0 < 0.35 and abs(y1 - y0) < 0.01  # 0.25 m/s forward for 1 s
    s.command(axes=(0, 1, 0))
    _drive(s, 1.0)
    assert s.cell.base_pose[1] - y1 > 0.15  # sideways (left)
    s.command(axes=(0, 0, -1))
    _drive(s, 1.0)
    assert s.cell.base_pose[2] - yaw0 < -math.radians(10)  # turned right
    s.command(button="hold")
    _drive(s, 0.5)  # the servos settle on the set point the stick left
    pose = s.cell.base_pose.copy()
    _drive(s, 0.5)
    assert np.abs(s.cell.base_pose - pose).max() < 5e-3
    # P6's arm jog: the nozzle moves in the base frame, towards the door on w (axis 0)
    s.attach(s.state, subtask="P6", autonomous=False)
    s.state.centre = s.cell.handle_center()
    n0 = s.cell.to_base(s.cell.nozzle)
    s.command(axes=(0, 0, 1))
    _drive(s, 1.0)
    n1 = s.cell.to_base(s.cell.nozzle)
    assert n1[2] - n0[2] > 0.03  # up
    s.command(axes=(1, 0, 0))
    _drive(s, 1.0)
    assert s.cell.to_base(s.cell.nozzle)[0] - n1[0] > 0.03  # forward
    s.close()


def test_a_person_clicks_the_handle_names_its_type_and_marks_its_bounds():
    s = TeleopDoor(scene=_easy("knob", distance=1.0))
    st = s.state
    job = _Manual(s, "P1")
    hud = s.hud()
    assert hud["controls"]["click"] == "point" and hud["mode"] == "image"
    handle, _ = patches(s._seen().rgb)  # what a person sees: the patch standing out from the door
    rr, cc = np.nonzero(handle)
    s.command(click=(cc.mean(), rr.mean()))  # the click ends P1
    assert job.join() == ("ok", 0.0)
    assert JUDGE.after(st, "P1") is None  # the marked point is on the handle
    assert any(m["label"] == "handle" for m in s.hud()["marks"])
    # P4: two clicks on opposite corners become the kinematic bounds; done ends it
    job = _Manual(s, "P4")
    s.hud()
    s.command(click=(cc.min() - 1, rr.min() - 1))
    assert s.corner is not None
    s.command(click=(cc.max() + 1, rr.max() + 1))
    s.command(button="done")
    assert job.join() == ("ok", 0.0)
    assert JUDGE.after(st, "P4") is None and st.model is None  # no model named: P5 next
    # P5: the choice ends it
    job = _Manual(s, "P5")
    s.command(choice="knob")
    assert job.join() == ("ok", 0.0) and st.model == "knob" and JUDGE.after(st, "P5") is None
    with pytest.raises(ValueError, match="choice must be one of"):
        s.command(choice="door knocker")
    s.close()


def test_a_person_aligns_the_base_from_the_readouts():
    s = TeleopDoor(scene=_easy(distance=1.7))
    st = s.state
    job = _Manual(s, "P2")
    for _ in range(200):
        d = s.hud(image=False)["distances"]
        if d["center"] is None:
            s.command(axes=(0.3, 0, 0))
        else:
            err = d["center"] - CAMERA_STANDOFF
            if abs(err) < 0.01:
                break
            s.command(axes=(float(np.clip(err / 0.2, -1, 1)), 0, 0))
        _drive(s, 0.1)
    s.command(button="done")
    verdict, _ = job.join()
    assert verdict == "ok" and JUDGE.after(st, "P2") is None
    assert s.autonomous  # handed back to the robot: the HUD polling no longer steps the physics


def test_coverage_on_the_hud_as_the_person_sprays_along_the_loop():
    s = TeleopDoor(scene=_easy("knob"))
    st = s.state
    # the robot's P1-P6 (autonomous modules) bring the nozzle to the coverage start
    rng = np.random.default_rng(0)
    for sub in ("P1", "P2", "P3", "P4", "P5", "P6"):
        with s.lock:  # as DoorModules.execute runs them
            st.cell.collisions.clear()
            assert AUTONOMOUS[sub](st, rng)[0] == "ok", sub
            st.cell.hold()
            st.cell.advance(2)
    job = _Manual(s, "P7")
    hud = s.hud(image=False)
    assert hud["coverage"] == 0.0 and "spray off" in hud["readouts"]
    s.command(axes=(1, 0))  # along the loop, spray still off: no dose
    _drive(s, 1.0)
    assert s.hud(image=False)["coverage"] == 0.0
    s.command(button="spray")
    for _ in range(200):
        _drive(s, 0.5)
        if s.loop.s >= s.loop.total:
            break
    hud = s.hud(image=False)
    assert hud["coverage"] >= 0.5 and f"coverage {100 * hud['coverage']:.1f} %" in hud["readouts"]
    s.command(button="done")
    assert job.join() == ("ok", 0.0)
    assert JUDGE.after(st, "P7") is None, st.cell.dose.coverage()


def test_cancel_ends_a_waiting_manual_module_as_a_fault_and_live_modules_hand_over():
    s = TeleopDoor(scene=_easy())
    job = _Manual(s, "P3")
    s.cancel("stopped by operator")
    assert job.join() == ("stopped by operator", 0.0)
    mods = DoorModules(live=s, scenes=lambda _tid: _easy())
    assert mods.live is s and mods.provides_recovery  # manual modules go to the person (next test)


def test_a_trial_through_the_executive_robot_modules_and_a_person_at_p5():
    """DoorModules(live=session) in the real executive: the robot's modules hold the cell (the polled HUD says
    AUTONOMOUS meanwhile, from another thread, with its own renderer), the person names the model
    at P5 from the widget's side, and the trial reaches the goal."""
    from vaplan.runtime import Executive, FailureHandling, FixedPlan, MemoryRecorder
    from vaplan.sim.disinfection import skeleton

    task = skeleton()
    s = TeleopDoor(scene=_easy("knob"), realistic=False)
    mods = DoorModules(live=s, seed=3, realistic=False,
                       scenes=lambda _tid: replace(generate_door_scene("knob", seed=7).clean(),
                                                   start=(DOOR_X - 1.6, 0.0, 0.0), handle_y=0.0))
    seen: set[tuple[str | None, bool]] = set()
    done = threading.Event()

    def person():
        while not done.is_set():
            s.tick()
            hud = s.hud(image=False)
            seen.add((hud["subtask"], hud["autonomous"]))
            if hud["subtask"] == "P5" and not hud["autonomous"]:
                s.command(choice="knob")
        s.close()  # a GL context is freed in the thread that made it

    t = threading.Thread(target=person, daemon=True)
    t.start()
    rec = MemoryRecorder()
    ex = Executive(task, FixedPlan([p for p in task.switchable if p != "P5"]), modules=mods, recorder=rec,
                   failure=FailureHandling(max_failures=6))
    try:
        r = ex.run_trial(trial_id="live1")
    finally:
        done.set()
        t.join(10)
    assert r.result == "success", r
    p5 = [e for e in rec.events if e["node"] == "tracking_mode"]
    assert p5 and p5[-1]["mode"] == "manual" and p5[-1]["result"] == "success"
    assert any(auto for _, auto in seen) and ("P5", False) in seen
    assert mods.state.coverage and mods.state.coverage[-1] >= 0.9


def _robot_does(s: TeleopDoor, *subs: str) -> None:
    """The robot's own (autonomous) modules run ``subs``, as DoorModules.execute runs them."""
    rng = np.random.default_rng(0)
    st = s.state
    for sub in subs:
        with s.lock:
            st.cell.collisions.clear()
            assert AUTONOMOUS[sub](st, rng)[0] == "ok", sub
            st.cell.hold()
            st.cell.advance(2)


def _mark(hud: dict, label: str) -> np.ndarray | None:
    at = [m["at"] for m in hud["marks"] if m.get("label") == label]
    return np.array(at[0][:2]) if at else None


def test_a_person_brings_the_handle_onto_the_centre_line_and_re_marks_it():
    sc = replace(generate_door_scene("lever", seed=4).clean(), start=(DOOR_X - 1.6, 0.0, 0.0), handle_y=0.12)
    s = TeleopDoor(scene=sc, realistic=False)  # the robot's P1, P2 on an idealised sensor
    st = s.state
    _robot_does(s, "P1", "P2")
    assert JUDGE.after(st, "P3") is not None  # the handle is off the arm's line
    job = _Manual(s, "P3")
    hud = s.hud()
    line = [m["at"][0] for m in hud["marks"] if m["kind"] == "vline"]
    assert line and hud["controls"]["click"] == "point"
    for _ in range(150):  # sideways until the handle patch sits on the centre line
        handle, _ = patches(s._seen().rgb)
        rr, cc = np.nonzero(handle)
        err = cc.mean() - line[0]
        if abs(err) < 2:
            break
        s.command(axes=(0, float(np.clip(-err / 40, -1, 1)), 0))  # image right = the base's right
        _drive(s, 0.1)
        s.hud()
    s.command(button="hold")
    _drive(s, 0.3)
    s.hud()
    handle, _ = patches(s._seen().rgb)
    rr, cc = np.nonzero(handle)
    s.command(click=(cc.mean(), rr.mean()))  # re-mark: the click does not end P3
    assert not job.thread.join(0.2) and job.thread.is_alive()
    s.command(button="done")
    assert job.join() == ("ok", 0.0)
    assert JUDGE.after(st, "P3") is None, st.cell.to_base(st.cell.handle_center())
    assert np.linalg.norm(st.target - st.cell.handle_center()) < 0.08  # the new mark is on the handle
    s.close()


def test_a_person_puts_the_tool_reticle_on_the_start_marker():
    s = TeleopDoor(scene=_easy("knob"), realistic=False)  # the robot's P1-P5 on an idealised sensor
    st = s.state
    _robot_does(s, "P1", "P2", "P3", "P4", "P5")
    assert JUDGE.after(st, "P6") is not None  # the nozzle is not at the start yet
    job = _Manual(s, "P6")
    hud = s.hud(image=False)
    assert _mark(hud, "start") is not None and _mark(hud, "tool") is not None
    assert any(r.startswith("range") for r in hud["readouts"])
    for _ in range(400):
        hud = s.hud(image=False)
        e = _mark(hud, "start") - _mark(hud, "tool")  # pixels: right and down
        rng_cm = float(next(r for r in hud["readouts"] if r.startswith("range")).split()[1])
        if np.all(np.abs(e) < 1.0) and abs(rng_cm) < 0.5:
            break
        near = 0.3 if np.abs(e).max() < 6 and abs(rng_cm) < 3 else 1.0
        s.command(axes=(near * float(np.clip(rng_cm / 10, -1, 1)), near * float(np.clip(-e[0] / 40, -1, 1)),
                        near * float(np.clip(-e[1] / 40, -1, 1))))
        _drive(s, 0.05)
    s.command(button="hold")
    _drive(s, 0.2)
    s.command(button="done")
    assert job.join() == ("ok", 0.0)
    assert JUDGE.after(st, "P6") is None, np.linalg.norm(st.cell.nozzle - Judge.start_point(st))
    s.close()
