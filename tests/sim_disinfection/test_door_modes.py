"""The disinfection cell with several modes and scenes: the modes and contexts of its task, the
cascade P1 as its own mode, the assisted P6 (simulated and live), the glare classifier measured on
rendered frames, and the contexts experiment, small."""

from __future__ import annotations

import json
import threading
from dataclasses import replace
from functools import partial

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from support import require_module, wait_until

require_module("mujoco")
require_module("scipy")

from vaplan.sim.disinfection import skeleton  # noqa: E402
from vaplan.sim.disinfection.door_scene import best_threshold, washed_out_fraction  # noqa: E402
from vaplan.sim.disinfection.door_world import DOOR_X, generate_door_scene  # noqa: E402

pytestmark = [pytest.mark.timeout(300)]


def _easy(kind="lever", seed=4):
    sc = generate_door_scene(kind, seed=seed).clean()
    return replace(sc, start=(DOOR_X - 1.6, 0.0, 0.0), handle_y=0.0)


# -- the task -------------------------------------------------------------------------------------
def test_the_cells_task_declares_the_modes_and_the_glare_context():
    t = skeleton(modes=True)
    assert dict(t.modes) == {"manual": 0.0, "assisted": 0.5, "autonomous": 1.0, "autonomous_cascade": 1.0}
    assert set(t.nodes["target_id"].modes) == {"autonomous", "manual", "autonomous_cascade"}
    for nid in ("placement", "placement_mb"):
        assert set(t.nodes[nid].modes) == {"autonomous", "manual", "assisted"}
    assert set(t.contexts) == {"clear", "glare"}
    assert sum(c.p for c in t.contexts.values()) == pytest.approx(1.0)
    assert "modes" not in type(skeleton()).__name__ and dict(skeleton().modes) == {"manual": 0.0, "autonomous": 1.0}


def test_the_modes_task_is_the_skeleton_with_the_extra_modes():
    """Without its extra modes, the modes file is the two-mode skeleton's graph (one edited, the
    other must follow)."""
    two, more = skeleton(), skeleton(modes=True)
    assert set(two.nodes) == set(more.nodes)
    for nid, node in two.nodes.items():
        m = more.nodes[nid]
        assert (m.kind, m.subtask) == (node.kind, node.subtask)
        for mode, md in node.modes.items():
            assert m.modes[mode] == md, (nid, mode)
        for extra in set(m.modes) - set(node.modes):
            like = {"autonomous_cascade": "autonomous", "assisted": "manual"}[extra]
            assert [g.failure_to for g in m.modes[extra].groups] == [g.failure_to for g in node.modes[like].groups]


# -- the classifier -------------------------------------------------------------------------------
@settings(max_examples=80, deadline=None)
@given(clear=st.lists(st.floats(0, 1), min_size=1, max_size=12), glare=st.lists(st.floats(0, 1), min_size=1,
                                                                                     max_size=12))
def test_best_threshold_is_right_on_as_many_as_any_cut(clear, glare):
    t, acc = best_threshold(clear, glare)
    right = (sum(x < t for x in clear) + sum(x >= t for x in glare)) / (len(clear) + len(glare))
    assert right == pytest.approx(acc)
    for cut in sorted(set(clear) | set(glare)) + [2.0]:  # every cut a plain search would try
        assert (sum(x < cut for x in clear) + sum(x >= cut for x in glare)) / (len(clear) + len(glare)) <= acc + 1e-12


def test_washed_out_fraction_counts_near_white_unclipped_pixels():
    img = np.zeros((4, 5, 3), np.uint8)
    img[0, :] = 230  # washed out
    img[1, :] = 255  # clipped
    img[2, :2] = (230, 230, 100)  # a bright colour, not white
    assert washed_out_fraction(img) == pytest.approx(5 / 20)
    with pytest.raises(ValueError):
        washed_out_fraction(np.zeros((4, 5)))


def test_the_classifier_separates_glare_from_clear_on_rendered_frames():
    """Accuracy measured on seeded random layouts the threshold was not chosen on."""
    from vaplan.sim.disinfection.door_scene import accuracy

    acc = accuracy(range(300, 310))
    assert acc >= 0.85, acc


def test_the_context_aware_policy_runs_the_classified_scenes_plan():
    from vaplan.runtime import ContextAware, Executive, FailureHandling, MemoryRecorder
    from vaplan.sim.disinfection.door_modules import DoorModules
    from vaplan.sim.disinfection.door_scene import GLARE, classify_glare

    task = skeleton(modes=True)
    plans = {"clear": {s: "autonomous" for s in task.switchable}, "glare": {s: "manual" for s in task.switchable}}
    mods = DoorModules(seed=1, scenes=lambda _t: _easy("lever"), glare_of=lambda tid: GLARE if "g" in tid else 0.0)
    pol = ContextAware(classify_glare, plans=plans,
                       observe=lambda ex: washed_out_fraction(mods.start_frame(ex.trial_id)))
    ex = Executive(task, pol, modules=mods, recorder=MemoryRecorder(), failure=FailureHandling(max_failures=0))
    for tid in ("c1", "g1"):
        ex.run_trial(trial_id=tid)
    assert pol.history == ["clear", "glare"]
    mods.close()


# -- the modules ----------------------------------------------------------------------------------
def test_the_cascade_mode_runs_the_haar_cascade(monkeypatch):
    from vaplan.runtime import Executive, FailureHandling, FixedPlan, MemoryRecorder
    from vaplan.sim.disinfection import door_autonomous
    from vaplan.sim.disinfection.door_modules import DoorModules

    calls = []
    real = door_autonomous.auto_target_haar
    monkeypatch.setattr(door_autonomous, "auto_target_haar", lambda st, rng: calls.append(1) or real(st, rng))
    task = skeleton(modes=True)
    plan = {s: "manual" for s in task.switchable} | {"P1": "autonomous_cascade", "P2": "autonomous"}
    rec = MemoryRecorder()
    mods = DoorModules(seed=2, scenes=lambda _t: _easy("lever"))
    ex = Executive(task, FixedPlan(plan), modules=mods, recorder=rec, failure=FailureHandling(max_failures=0))
    ex.run_trial(trial_id="t1")
    p1 = [e for e in rec.events if e["node"] == "target_id"]
    assert p1 and p1[0]["mode"] == "autonomous_cascade" and calls == [1]
    plan["P1"] = "autonomous"  # the depth detector: no cascade
    ex = Executive(task, FixedPlan(plan), modules=mods, recorder=rec, failure=FailureHandling(max_failures=0))
    ex.run_trial(trial_id="t2")
    assert calls == [1]
    mods.close()


def _bounded(seed=3, kind="lever"):
    """A trial state after the robot's P1-P5 on an easy scene (idealised sensor)."""
    from vaplan.sim.disinfection.door_autonomous import AUTONOMOUS
    from vaplan.sim.disinfection.door_state import TrialState
    from vaplan.sim.disinfection.door_world import DoorCell

    st_ = TrialState("a", DoorCell(_easy(kind), seed=seed, realistic=False))
    rng = np.random.default_rng(0)
    for sub in ("P1", "P2", "P3", "P4", "P5"):
        assert AUTONOMOUS[sub](st_, rng)[0] == "ok", sub
        st_.cell.hold()
        st_.cell.advance(2)
    st_.cell.stow_arm()  # the arm out of the picture: the person sees the handle
    st_.cell.advance(20)
    return st_


def test_the_assisted_p6_moves_misplaced_bounds_to_the_persons_mark():
    """Bounds 4 cm off sideways: the person's mark of the coverage start moves them back (within 1.5 cm),
    the robot servos the nozzle to the moved plan's start, the judge passes P6."""
    from vaplan.sim.disinfection.door_assisted import operator_mark, servo_to_mark
    from vaplan.sim.disinfection.door_judge import JUDGE
    from vaplan.sim.operator_model import OperatorModel

    st_ = _bounded()
    good = st_.centre.copy()
    st_.centre = good + np.array([0.0, 0.04, 0.0])
    op = OperatorModel("sharp", px_noise=0.5, think=1.0)
    mark, extra = operator_mark(st_, np.random.default_rng(1), op)
    assert mark is not None and extra > 0
    verdict, secs = servo_to_mark(st_, mark, extra)
    assert verdict == "ok" and secs > extra
    assert abs(st_.centre[1] - good[1]) < 0.015, (st_.centre, good)
    assert JUDGE.after(st_, "P6") is None
    st_.cell.close()


def test_the_assisted_p6_refuses_a_mark_off_the_handle():
    from vaplan.sim.disinfection.door_assisted import servo_to_mark

    st_ = _bounded()
    col, row, _ = st_.cell.project(st_.centre + np.array([0.0, 0.4, 0.4]))  # the door, far from the handle
    assert servo_to_mark(st_, (col, row), 0.0)[0] == "coverage start marked off the handle"
    assert servo_to_mark(st_, None, 0.0)[0] == "no coverage start marked"
    st_.cell.close()


def test_a_live_person_marks_the_coverage_start_and_the_robot_servos():
    """DoorModules(live=session).execute(ctx, "assisted"): the session hands the person a click
    (P6/assisted), the robot servos after it, the judge passes P6."""
    from types import SimpleNamespace

    from vaplan.runtime import Success
    from vaplan.sim.disinfection.door_modules import DoorModules
    from vaplan.sim.disinfection.door_teleop import CONTROLS, TeleopDoor

    assert CONTROLS["P6/assisted"]["click"] == "point"
    st_ = _bounded()
    s = TeleopDoor(scene=_easy(), realistic=False)
    mods = DoorModules(live=s, seed=0, realistic=False)
    mods.state = st_
    task = skeleton(modes=True)
    ctx = SimpleNamespace(trial_id="a", node="placement", subtask="P6", task=task, successors=["coverage"],
                          retry=0, attempt=0, visit=0, operator_id=None, trial_index=0, group=0)
    out = {}
    job = threading.Thread(target=lambda: out.update(r=mods.execute(ctx, "assisted")), daemon=True)
    job.start()
    wait_until(lambda: s.subtask == "P6/assisted" and not s.autonomous, what="the assisted P6 handed to the person")
    hud = s.hud(image=False)
    assert hud["controls"]["click"] == "point"
    planned = [m["at"] for m in hud["marks"] if m.get("label") == "planned start"]
    assert planned
    s.command(click=tuple(planned[0]))  # the plan's own start
    job.join(60)
    assert isinstance(out.get("r"), Success), out
    s.close()


# -- the experiment -------------------------------------------------------------------------------
def test_the_contexts_experiment_runs_small_and_its_json_has_the_documented_keys(tmp_path, monkeypatch, capsys):
    from vaplan.cli import main
    from vaplan.sim.disinfection import door_contexts

    monkeypatch.setattr(door_contexts, "DATA_PLANS", {"auto": ("P1", "P2", "P3", "P4", "P5", "P6", "P7")})
    monkeypatch.setattr(door_contexts, "EXTRA_PLANS", {"x": {"P1": "autonomous_cascade", "P6": "assisted"}})
    monkeypatch.setattr(door_contexts, "run_contexts", partial(door_contexts.run_contexts, scenes="easy",
                                                               max_failures=0))
    rc = main(["experiment", "disinfection", "--contexts", "--validation", "1", "--workers", "1", "--json",
               "--out", str(tmp_path / "c")])
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    assert set(door_contexts.SUMMARY_KEYS) <= set(s)
    assert {"modes", "predicted", "measured", "stderr", "n", "aborted"} <= set(s["blind"])
    assert {"plans", "predicted", "predicted_at_classifier", "measured", "n"} <= set(s["aware"])
    assert {"predicted", "predicted_at_classifier", "measured", "ci95", "n"} <= set(s["value_of_scene_analysis"])
    assert [c["name"] for c in s["contexts"]] == ["clear", "glare"]
    assert s["blind"]["n"] == s["aware"]["n"] == 1
    assert (tmp_path / "c" / "summary.json").exists() and (tmp_path / "c" / "fitted_contexts.yaml").exists()
    import vaplan

    fitted = vaplan.load_task(tmp_path / "c" / "fitted_contexts.yaml")
    assert set(fitted.contexts) == {"clear", "glare"} and "assisted" in fitted.nodes["placement"].modes


@pytest.mark.parametrize("argv, place", [
    (["--contexts", "--perturb", "track"], "--perturb"),
    (["--contexts", "--validation", "0"], "--validation"),
    (["--validation", "2"], "--validation"),
    (["--contexts", "--operators", "0"], "--operators"),
])
def test_a_bad_contexts_flag_is_one_line_exit_2(tmp_path, argv, place):
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "vaplan", "experiment", "disinfection", *argv, "--out",
                        str(tmp_path / "x")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and place in r.stderr, r.stderr
