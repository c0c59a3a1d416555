"""The Ch. 2 experiment's parts: the scenarios' worlds, the six hand-set levels, the selection rule
(against a plain reference) and VAP's ladder on a fitted skeleton."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from support import require_module

require_module("mujoco")
require_module("cv2")

import vaplan  # noqa: E402
from vaplan.errors import InputError  # noqa: E402
from vaplan.sim.phases import one_pass  # noqa: E402
from vaplan.sim.picking import skeleton  # noqa: E402
from vaplan.sim.picking.ch2_experiment import (  # noqa: E402
    FAILURE_TOLERANCE,
    LEVELS,
    OPERATOR_SUBTASKS,
    choose,
    hand_set_level,
    vap_ladder,
)
from vaplan.sim.picking.ch2_worlds import (  # noqa: E402
    SCENARIOS,
    ScenarioModules,
    check_scenarios,
    scenario_scene,
)


def test_scenarios_lay_out_one_four_and_eight_objects():
    for seed in range(6):
        single, multi, cl = (scenario_scene(s, seed=seed) for s in SCENARIOS)
        assert (len(single.objects), single.n_targets) == (1, 1)
        assert (len(multi.objects), multi.n_targets, multi.condition) == (4, 4, "uncluttered")
        assert (len(cl.objects), cl.n_targets, cl.condition) == (8, 4, "cluttered")
        # the single item is one of the four items, as it looks in the multi-item layout
        assert single.objects[0].rgb in {o.rgb for o in multi.objects}
        assert single.objects[0].name == "target0"
        assert scenario_scene("cluttered", seed=seed) == cl  # a seed is a layout
    # the single item is not always the same one
    assert len({scenario_scene("single", seed=s).objects[0].rgb for s in range(20)}) > 1


def test_a_single_item_trial_has_only_that_item_in_the_cell():
    mods = ScenarioModules("single", seed=2)
    st_ = mods.new_trial("t1")
    assert len(st_.cell.scene.objects) == 1 and st_.cell.scene.n_targets == 1
    mods.close()


@pytest.mark.parametrize("bad", [("messy",), (), ("single", "tidy")])
def test_unknown_or_no_scenario_is_an_input_error(bad):
    with pytest.raises(InputError, match="--scenarios"):
        check_scenarios(bad)
    assert check_scenarios(("cluttered", "single")) == ("single", "cluttered")


def _manual(auto):
    m = set(OPERATOR_SUBTASKS) - set(auto)
    return m - {"P3"} if "P1" in m else m


def test_the_six_levels_are_the_six_plans_the_operator_can_make():
    # the thesis' list (l.520-531): what the user sets at each level
    assert {a: _manual(auto) for a, auto in LEVELS.items()} == {
        1: set(), 2: {"P1"}, 3: {"P2"}, 4: {"P3"}, 5: {"P3", "P2"}, 6: {"P1", "P2"}}
    assert all({"P4", "P5"} <= set(auto) for auto in LEVELS.values())
    # every subset of the operator's subtasks is one of them, and the mapping finds it
    for k in range(4):
        for manual in itertools.combinations(OPERATOR_SUBTASKS, k):
            auto = set(OPERATOR_SUBTASKS) - set(manual) | {"P4", "P5"}
            assert _manual(LEVELS[hand_set_level(auto)]) == _manual(auto)


def _reference(stats, tol):
    best = None
    for a in sorted(stats):
        f, t = stats[a]
        if any(f2 < f - tol - 1e-12 for f2, _ in stats.values()):
            continue
        if best is None or t < stats[best][1]:
            best = a
    return best


@settings(max_examples=200, deadline=None)
@given(st.dictionaries(st.integers(1, 6), st.tuples(st.sampled_from([0.0, 0.05, 0.1, 0.25, 0.5, 1.0]),
                                                      st.floats(1.0, 100.0)), max_size=6),
       st.sampled_from([0.0, FAILURE_TOLERANCE, 0.2]))
def test_choose_matches_a_plain_reference(stats, tol):
    assert choose(stats, tolerance=tol) == _reference(stats, tol)


def test_choose_on_the_published_tables_gives_the_thesis_optima():
    # Tables 2.1/2.2: the single- and multi-item optimum A_L 3, the cluttered one 5 (l.613)
    from vaplan.sim.picking.ch2_experiment import PUBLISHED

    got = {s: choose({a + 1: (p["failure"][a], p["time"][a]) for a in range(6)}, tolerance=0.0)
           for s, p in PUBLISHED.items()}
    assert got == {"single": 3, "multi": 3, "cluttered": 5}


def test_vap_ladder_ranks_by_autonomous_success_and_prices_each_rung_for_one_pass():
    sk = skeleton()
    # autonomous P2 the least reliable, then P1, then P3 (the file's placeholders changed)
    values = {"nodes.select.autonomous.next[0].p": 0.95, "nodes.xy_auto.autonomous.next[0].p": 0.85,
              "nodes.roll_first.autonomous.next[0].p": 0.6, "nodes.roll_second.autonomous.next[0].p": 0.6}
    fitted = sk.with_values(values)
    table = {"autonomous_success": {"P3": 0.95, "P1": 0.85, "P2": 0.6, "P4": 0.9, "P5": 0.8}}
    v = vap_ladder(table, fitted)
    assert v["ranking"] == ["P3", "P1", "P2"]
    assert [r["a_l"] for r in v["rungs"]] == [1, 3, 6, 6]
    single = one_pass(fitted)
    for r in v["rungs"]:
        e = vaplan.expected_cost(single, LEVELS[r["a_l"]])
        assert r["failure"] == pytest.approx(1 - e.success_probability)
        assert r["time"] == pytest.approx(e.expected_cost)
    assert v["choice"] == choose({r["a_l"]: (r["failure"], r["time"]) for r in v["rungs"]})
    # a worse P3 moves it down the ranking
    table["autonomous_success"]["P3"] = 0.5
    assert vap_ladder(table, fitted)["ranking"] == ["P1", "P2", "P3"]
