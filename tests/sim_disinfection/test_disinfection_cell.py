"""The disinfection cell: coverage geometry, dose map, perception, and each module on easy scenes."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from support import require_module
from vaplan.sim import OperatorModel
from vaplan.sim.disinfection.coverage import COVERAGE_MODELS, coverage_path
from vaplan.sim.disinfection.door_autonomous import AUTONOMOUS
from vaplan.sim.disinfection.door_judge import JUDGE
from vaplan.sim.disinfection.door_manual import MANUAL, manual_target, manual_track
from vaplan.sim.disinfection.door_modules import DoorModules
from vaplan.sim.disinfection.door_motion import back_off, reset, servo_nozzle
from vaplan.sim.disinfection.door_operators import make_disinfection_operators, patches
from vaplan.sim.disinfection.door_state import MODULE_TIMEOUT, TrialState

pytestmark = [pytest.mark.timeout(300)]


@settings(max_examples=60, deadline=None)
@given(model=st.sampled_from(COVERAGE_MODELS), hy=st.floats(0.01, 0.15), hz=st.floats(0.01, 0.2),
       standoff=st.floats(0.05, 0.2))
def test_coverage_loops_surround_the_grip_in_front_of_it(model, hy, hz, standoff):
    c = np.array([2.5, 0.1, 1.0])
    half = np.array([0.012, hy, hz])
    pos, aims = coverage_path(c, half, model, standoff=standoff)
    assert np.all(pos[:, 0] < c[0] - half[0])  # never behind the grip's front face
    # the first ring passes outside the grip's extent along the model's long axis
    ring = pos[: len(pos) // 2]
    if model == "lever":
        assert np.max(np.abs(ring[:, 1] - c[1])) >= hy
    elif model == "bar":
        assert np.max(np.abs(ring[:, 2] - c[2])) >= hz
    else:
        assert np.max(np.hypot(ring[:, 1] - c[1], ring[:, 2] - c[2])) >= max(hy, hz)
    # aims lie on the grip's axis segment, within its extent
    assert np.all(np.abs(aims[:, 1] - c[1]) <= hy + 1e-9) and np.all(np.abs(aims[:, 2] - c[2]) <= hz + 1e-9)
    assert np.allclose(aims[:, 0], c[0])


def test_unknown_coverage_model_is_one_line():
    from vaplan.errors import InputError

    with pytest.raises(InputError, match="unknown coverage model 'disc'"):
        coverage_path([0, 0, 0], [0.01, 0.01, 0.01], "disc")


@pytest.fixture(scope="module")
def mujoco():
    return require_module("mujoco")


def _cell(kind="lever", seed=0, distance=1.6, realistic=False, **kw):
    """An easy scene: straight in front of a clean door (no clutter, a calibrated robot), with the
    idealised depth camera unless ``realistic``."""
    from vaplan.sim.disinfection.door_world import DOOR_X, DoorCell, generate_door_scene

    sc = generate_door_scene(kind, seed=seed).clean()
    sc = replace(sc, start=(DOOR_X - distance, 0.0, 0.0), **{"handle_y": 0.0, **kw})  # straight in front: easy
    return DoorCell(sc, seed=seed, realistic=realistic)


def test_dose_map_reaches_only_what_the_spray_sees(mujoco):
    from vaplan.sim.disinfection.door_world import STANDOFF

    cell = _cell("knob", distance=STANDOFF)
    st_ = TrialState("t", cell)
    d = cell.dose
    assert len(d.points) > 50 and np.all(d.normals[:, 0] < math.cos(math.radians(80)))
    assert d.coverage() == 0.0
    # nozzle pointed away from the handle: nothing exposed
    assert not d.exposed(cell).any()
    # in front of the knob, pointing at it: only front-facing points, none facing the door
    centre = cell.handle_center()
    servo_nozzle(st_, centre - np.array([0.10, 0.0, 0.0]), centre, tol=0.01, timeout=20.0)
    hit = d.exposed(cell)
    assert hit.any() and np.all(d.normals[hit, 0] < 0.5)
    assert np.all(np.linalg.norm(d.points[hit] - cell.nozzle, axis=1) <= 0.30)


def test_perception_measures_plane_yaw_and_finds_the_handle(mujoco):
    from vaplan.sim.disinfection import door_perception as vis
    from vaplan.sim.disinfection.door_world import DOOR_X, DoorCell, generate_door_scene

    for seed, yaw in ((1, 0.15), (2, -0.1), (3, 0.0)):
        sc = replace(generate_door_scene("bar", seed=seed).clean(), start=(DOOR_X - 1.5, 0.0, yaw), handle_y=0.0)
        cell = DoorCell(sc, seed=seed, realistic=False)
        f = cell.frame()
        plane = vis.door_plane(f.depth, f.focal)
        assert plane is not None and abs(plane.yaw + yaw) < math.radians(1.0)
        true_distance = (DOOR_X - cell.base_pose[0] - 0.09 * math.cos(yaw)) * math.cos(yaw)
        assert abs(plane.distance - true_distance) < 0.03
        det = vis.find_handle(f.depth, f.focal, plane)
        col, row, _ = cell.project(cell.handle_center())
        assert det is not None and abs(det.centroid[0] - col) < 6 and abs(det.centroid[1] - row) < 12
    # invalid depth is masked, never filled: a frame with no valid depth has no plane
    assert vis.door_plane(np.zeros((240, 320), np.float32), f.focal) is None
    junk = np.full((240, 320), np.nan, np.float32)
    junk[::2] = -1.0
    assert vis.door_plane(junk, f.focal) is None


@pytest.mark.parametrize("kind", ["lever", "knob", "bar"])
def test_autonomous_modules_do_the_task_on_an_easy_scene(mujoco, kind):
    from vaplan.sim.disinfection.coverage import COVERAGE_THRESHOLD

    cell = _cell(kind, seed=4)
    st_ = TrialState("t", cell)
    rng = np.random.default_rng(0)
    for sub in ("P1", "P2", "P3", "P4", "P5", "P6", "P7"):
        cell.collisions.clear()
        verdict, extra = AUTONOMOUS[sub](st_, rng)
        cell.hold()
        cell.advance(2)
        assert verdict == "ok", (sub, verdict)
        assert JUDGE.after(st_, sub) is None, (sub, JUDGE.after(st_, sub))
    assert st_.model == kind
    assert cell.dose.coverage() >= COVERAGE_THRESHOLD


def test_arm_holds_still_while_the_base_drives_after_a_back_off(mujoco):
    """A P1 fault's recovery backs the nozzle off and the process goes on at P3, which drives the
    base about 0.7 m to the door: the arm keeps its joints meanwhile (it does not go on turning the
    tool towards the back-off's aim point, winding the wrist onto its limits), and the autonomous
    P4-P6 then bring the nozzle to the coverage start."""

    cell = _cell("knob", seed=0, handle_y=0.1)
    st_ = TrialState("t", cell)
    rng = np.random.default_rng(0)
    assert AUTONOMOUS["P1"](st_, rng)[0] == "ok"
    back_off(st_)
    arm = slice(cell._qadr["j1"], cell._qadr["j1"] + 6)
    q = np.array(cell.data.qpos[arm])
    start = cell.base_pose
    for sub in ("P3", "P4", "P5", "P6"):
        cell.collisions.clear()
        verdict, _extra = AUTONOMOUS[sub](st_, rng)
        cell.hold()
        cell.advance(2)
        if sub == "P3":
            assert cell.base_pose[0] - start[0] > 0.5  # the base did drive
            assert np.max(np.abs(np.array(cell.data.qpos[arm]) - q)) < 0.05
        assert verdict == "ok", (sub, verdict)
        assert JUDGE.after(st_, sub) is None, (sub, JUDGE.after(st_, sub))
    cell.close()


def test_manual_modules_decide_from_the_hud_only(mujoco, monkeypatch):
    """A skilled operator does the task; their modules never read the simulator's ground truth."""
    from vaplan.sim.disinfection.door_world import DoorCell

    op = OperatorModel("steady", px_noise=1.0, height_noise=0.02, latency=0.2, hand_noise=0.03,
                       tolerance_px=3.0, tolerance_height=0.015, tolerance_angle=math.radians(2.0), think=1.0,
                       novice=1.0)
    cell = _cell("bar", seed=5)
    st_ = TrialState("t", cell)
    rng = np.random.default_rng(1)

    def forbidden(self, *a, **k):
        raise AssertionError("a manual module read the ground truth")

    for sub in ("P1", "P2", "P3", "P4", "P5", "P6", "P7"):
        cell.collisions.clear()
        with monkeypatch.context() as mp:
            mp.setattr(DoorCell, "handle_center", forbidden)
            verdict, extra = MANUAL[sub](st_, rng, op)
        cell.hold()
        cell.advance(2)
        assert verdict in ("ok", "retry"), (sub, verdict)
        assert extra > 0  # decision and reaction time
        assert JUDGE.after(st_, sub) is None, (sub, JUDGE.after(st_, sub))


def test_collision_is_a_fault_from_the_physics(mujoco):

    cell = _cell("knob")
    st_ = TrialState("t", cell)
    cell.drive(0.4, 0.0, 0.0)  # straight into the door
    for _ in range(200):
        cell.advance(1)
        if cell.collisions:
            break
    assert cell.collisions and "collision" in JUDGE.after(st_, "P2")


def test_executive_runs_the_skeleton_and_recovers_through_failure_transitions(mujoco):
    """A trial through the real executive: every fault continues where the task graph's
    failure_to says, after a measured recovery row, and the trial finishes."""
    from vaplan.runtime import Executive, FailureHandling, FixedPlan, MemoryRecorder
    from vaplan.sim.disinfection import DoorModules, skeleton
    from vaplan.sim.disinfection.door_world import DOOR_X, generate_door_scene

    task = skeleton()

    def scenes(tid):
        # a knob the default P5 rule reads right, and a start the camera sees
        return replace(generate_door_scene("knob", seed=7).clean(), start=(DOOR_X - 1.6, 0.0, 0.0), handle_y=0.0)

    mods = DoorModules(seed=3, scenes=scenes, realistic=False)
    rec = MemoryRecorder()
    ex = Executive(task, FixedPlan(task.switchable), modules=mods, recorder=rec,
                   failure=FailureHandling(max_failures=6))
    r = ex.run_trial(trial_id="a1")
    mods.close()
    assert r.result == "success", r
    nodes = [e["node"] for e in rec.events]
    assert nodes[0] == "S" and nodes[-1] == "coverage"
    for i, e in enumerate(rec.events):
        if e["result"] == "fault":  # followed by its recovery, then the failure_to node
            assert rec.events[i + 1]["mode"] == "recovery"
            g = task.nodes[e["node"]].modes[e["mode"]].groups[0]
            assert rec.events[i + 2]["node"] == g.failure_to
    assert mods.sim_seconds > 0 and mods.coverages and mods.coverages[-1] >= 0.9


@settings(max_examples=40, deadline=None)
@given(big=st.tuples(st.integers(30, 120), st.integers(30, 90)), small=st.tuples(st.integers(160, 280), st.integers(130, 180)),
       look=st.tuples(st.floats(0, 319), st.floats(0, 239)))
def test_handle_patch_is_the_largest_or_the_one_nearest_the_look(big, small, look):
    """Two compact patches on a plain door: without a look the handle is the one of larger area
    weighted by the person's prior that a handle is at hand height (the picture's middle band, a
    Gaussian of 0.15 of the height), with one the patch whose centre is nearest the look (a plain
    distance comparison)."""
    require_module("scipy")

    img = np.full((240, 320, 3), (140, 150, 115), np.uint8)
    spots = {"big": (big, 7), "small": (small, 3)}
    for (c, r), half in spots.values():
        img[r - half:r + half + 1, c - half:c + half + 1] = (190, 190, 200)
    handle, _ = patches(img)

    def weight(k):
        (_c, r), half = spots[k]
        return (2 * half + 1) ** 2 * math.exp(-0.5 * ((r + 0.5 - 120) / (0.15 * 240)) ** 2)

    first, other = sorted(spots, key=weight, reverse=True)
    assume(weight(first) > 1.01 * weight(other))
    (c, r), _ = spots[first]
    (c2, r2), _ = spots[other]
    assert handle[r, c] and not handle[r2, c2]
    handle, _ = patches(img, near=look)
    nearest = min(spots, key=lambda k: math.hypot(spots[k][0][0] - look[0], spots[k][0][1] - look[1]))
    (c, r), _ = spots[nearest]
    assert handle[r, c] and handle.sum() == (2 * spots[nearest][1] + 1) ** 2


def test_manual_tracking_does_not_fail_the_same_way_again(mujoco):
    """A layout of the measured run where manual P3 timed out on every attempt (the robot's arm in
    the picture taken for the handle, the knob small): after P1 and P2, repeated manual P3
    attempts (a reset between them) reach the judge's arm line, and the operator counts them (that
    run's world: a clean door, the idealised sensor)."""
    from vaplan.sim.disinfection.door_world import DoorCell, generate_door_scene

    op = make_disinfection_operators(3, seed=0)[2]
    seed = DoorModules(seed=0).layout_seed("datamixed-op3-002")
    cell = DoorCell(generate_door_scene(seed=seed).clean(), seed=seed, realistic=False)  # that run's world
    st_ = TrialState("t", cell)
    verdicts = []
    try:
        for k in range(3):
            rng = np.random.default_rng(k)
            assert manual_target(st_, rng, op)[0] == "ok" and JUDGE.after(st_, "P1") is None
            AUTONOMOUS["P2"](st_, rng)  # a failed alignment goes on at P3 too (Model III)
            verdict, _ = manual_track(st_, rng, op)
            verdicts.append(JUDGE.after(st_, "P3") if verdict == "ok" else verdict)
            reset(st_)
    finally:
        cell.close()
    assert verdicts.count(None) >= 2, verdicts
    assert st_.tracks == 3


@pytest.mark.parametrize("side", [-1.0, 1.0])
def test_manual_tracking_looks_for_a_handle_out_of_the_picture(mujoco, side):
    """Aligned but half a metre beside the handle, no P1 mark (the all-manual path after a P2
    that lost the handle): the operator looks around, finds it and centres it before the time-out
    instead of waiting for it to appear."""
    from vaplan.sim.disinfection.door_world import DOOR_X, STANDOFF, DoorCell, generate_door_scene

    op = make_disinfection_operators(3, seed=0)[1]
    sc = replace(generate_door_scene("knob", seed=9).clean(), start=(DOOR_X - STANDOFF, -0.39 * side, 0.0),
                 handle_y=0.13 * side)
    cell = DoorCell(sc, seed=9, realistic=False)
    st_ = TrialState("t", cell)
    try:
        assert not JUDGE.in_view(st_)
        verdict, _ = manual_track(st_, np.random.default_rng(0), op)
        assert verdict == "ok" and JUDGE.after(st_, "P3") is None, verdict
        assert cell.time < MODULE_TIMEOUT
    finally:
        cell.close()


def test_a_live_trial_starts_with_the_handle_in_the_middle_of_the_view(mujoco):
    """The console's live door cell (``live_modules``): each trial's random layout with the robot's
    start turned to the handle, so the person's first camera view is the door. The plain layouts
    of the same trials start where they were (same place), some with the handle far off centre."""
    from vaplan.sim.disinfection import live_modules

    live, plain = live_modules(None, seed=0), DoorModules(seed=0)
    off = []
    for k in range(6):
        tid = f"live-{k}"
        a, b = live.new_trial(tid).cell, plain.new_trial(tid).cell
        try:
            assert a.scene.start[:2] == b.scene.start[:2] and a.scene.handle == b.scene.handle
            col, row, depth = a.project(a.handle_center())
            assert depth > 0 and abs(col - (a.width - 1) / 2) < a.width / 10 and 0 <= row < a.height
            off.append(abs(b.project(b.handle_center())[0] - (b.width - 1) / 2))
        finally:
            a.close()
            b.close()
    assert max(off) > a.width / 10
