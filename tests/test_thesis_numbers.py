"""The published thesis numbers: the checks that hold (README, "Thesis vs vaplan"), and ours."""

from __future__ import annotations

import itertools
import math

import pytest

import vaplan
from vaplan.planners import is_convex, optimal_level

TABLE_5_2 = [69.5, 56.3, 47.1, 42.2, 42.3, 44.7, 50.7]
TABLE_5_4 = [78.7, 56.9, 48.3, 48.5, 49.0, 49.9, 50.7]
# Table 5.5: (mu', average middle, average delta, low middle, low delta)
TABLE_5_5 = [(1.33, 0.14, 1.18, 14.93, 16.26), (1.71, 0.26, 1.44, 11.26, 12.97), (2.09, 0.82, 1.26, 0.25, 1.83),
             (2.47, 2.34, 0.12, 0.56, 1.90), (2.85, 1.31, 1.53, 0.59, 2.25), (3.23, 1.08, 2.14, 0.44, 2.78),
             (3.61, 1.44, 2.16, 0.62, 2.98)]
# Tables 6.3 / 6.4: per level (pred, meas) x trials 1-3, and the printed Av. Error (%)
TABLE_6_3 = [(15.3, 15.0, 15.8, 16.4, 15.3, 16.2), (13.6, 13.5, 14.6, 14.7, 13.3, 15.5), (12.4, 12.5, 14.2, 13.9, 11.5, 13.2),
             (12.1, 12.6, 14.9, 12.8, 11.6, 11.7), (13.1, 13.7, 15.7, 13.0, 13.2, 16.2), (15.6, 15.8, 16.6, 15.0, 15.6, 16.5)]
TABLE_6_4 = [(19.6, 19.0, 18.7, 21.2, 16.8, 16.6), (16.5, 15.5, 17.5, 15.3, 16.2, 15.7), (17.1, 14.5, 18.7, 19.1, 16.5, 14.3),
             (19.4, 20.1, 20.7, 20.4, 17.6, 15.1), (22.8, 21.1, 23.5, 20.7, 20.1, 17.6), (28.1, 30.5, 26.3, 27.7, 22.8, 22.7)]


def test_table_5_2_is_convex_with_an_interior_optimum():
    assert is_convex(TABLE_5_2)
    assert optimal_level(TABLE_5_2) == 3  # 0-based index of the printed level 4
    assert 0 < optimal_level(TABLE_5_2) < len(TABLE_5_2) - 1


def test_table_5_4_is_not_quite_convex():
    assert not is_convex(TABLE_5_4)  # 49.0 - 2 * 49.9 + 50.7 = -0.1
    assert optimal_level(TABLE_5_4) == 2  # printed level 3, as the text says


def test_prose_arithmetic_of_section_5_3():
    assert TABLE_5_2[-1] - min(TABLE_5_2) == pytest.approx(8.5)
    manual_only = min(TABLE_5_2) + 43.7
    assert (manual_only - min(TABLE_5_2)) / manual_only == pytest.approx(0.51, abs=0.005)
    assert 120.1 / manual_only == pytest.approx(1.40, abs=0.005)
    assert 120.1 - min(TABLE_5_4) == pytest.approx(71.7, abs=0.15)
    assert 71.7 / 120.1 == pytest.approx(0.60, abs=0.005)
    assert TABLE_5_4[-1] - min(TABLE_5_4) == pytest.approx(2.4)


def test_table_5_5_delta_column():
    mus = [r[0] for r in TABLE_5_5]
    assert all(b - a == pytest.approx(0.38, abs=0.005) for a, b in zip(mus, mus[1:], strict=False))
    for mu, avg_mid, avg_d, low_mid, low_d in TABLE_5_5:
        assert abs(mu - avg_mid) == pytest.approx(avg_d, abs=0.015)
        assert min(abs(abs(mu - low_mid) - low_d), abs(mu + low_mid - low_d)) <= 0.015


def test_table_5_6_left_sides_are_products():
    assert math.prod([0.0014, 0.437, 0.151]) == pytest.approx(9.557e-5, rel=0.05)
    assert math.prod([0.056, 0.711, 0.696, 3.672]) == pytest.approx(0.102, rel=0.01)


@pytest.mark.parametrize("table,printed", [(TABLE_6_3, [0.6, -7.6, 9.5]), (TABLE_6_4, [-4.1, -1.8, -8.5])])
def test_av_error_rows(table, printed):
    got = [100 * sum((r[2 * k + 1] - r[2 * k]) / r[2 * k + 1] for r in table) / len(table) for k in range(3)]
    matches = [abs(g - p) <= 0.15 for g, p in zip(got, printed, strict=True)]
    if table is TABLE_6_3:
        assert matches == [False, True, True]  # uncluttered trial 1: 1.3 %, printed 0.6 %
    else:
        assert all(matches)


@pytest.mark.parametrize("name,semantics,costs,opt,convex", [
    ("disinfection", "finish", [286.3, 286.3, 270.4, 270.4, 277.8, 285.6, 296.6, 1077.0], 3, False),
    ("disinfection_low_performer", "finish", [4864.6, 1058.2, 723.5, 489.2, 489.2, 489.2, 510.4, 1077.0], 5, True),
    ("bin_picking_uncluttered", "finish", [32.5, 29.5, 26.6, 26.6, 29.4, 60.2], 3, True),
    ("bin_picking_cluttered", "finish", [44.5, 42.2, 42.2, 57.1, 82.4, 192.3], 2, True),
    ("disinfection", "thesis", [255.1, 218.4, 211.3, 211.3, 211.3, 216.0, 289.4, 1028.8], 4, True),
    ("disinfection_low_performer", "thesis", [3428.9, 767.0, 529.9, 391.4, 391.4, 391.4, 499.1, 1028.8], 5, True),
    ("bin_picking_uncluttered", "thesis", [16.9, 15.3, 13.8, 13.8, 15.3, 19.1], 3, True),
    ("bin_picking_cluttered", "thesis", [17.9, 16.6, 16.0, 16.0, 16.6, 17.0], 3, False),
])
def test_our_numbers_in_the_readme_table(examples_dir, name, semantics, costs, opt, convex):
    task = vaplan.load_task(examples_dir / f"{name}.yaml")
    res = vaplan.levels(task, semantics=semantics)
    assert [round(c, 1) for c in res.costs] == costs
    assert res.optimal_level == opt and res.convex is convex
    assert 0 < res.optimal_level < len(res.levels) - 1  # optimum in the interior
    best = vaplan.optimum(task, semantics=semantics)
    assert best.expected_cost == pytest.approx(res.optimal.expected_cost)  # greedy gap 0
    if semantics == "finish":  # every failure goes somewhere: each plan of the ladder finishes
        assert all(vaplan.expected_cost(task, lv.autonomous).success_probability == pytest.approx(1.0)
                   for lv in res.levels)


@pytest.mark.parametrize("name,finish,thesis", [
    ("disinfection", ["P1", "P2", "P5", "P7", "P6", "P3", "P4"], ["P3", "P6", "P1", "P5", "P7", "P2", "P4"]),
])
def test_greedy_orders_in_the_readme_table(examples_dir, name, finish, thesis):
    task = vaplan.load_task(examples_dir / f"{name}.yaml")
    assert [lv.switched for lv in vaplan.levels(task).levels[1:]] == finish
    assert [lv.switched for lv in vaplan.levels(task, semantics="thesis").levels[1:]] == thesis


def _as_printed(task: vaplan.Task) -> vaplan.Task:
    """Table 5.1's "Prob." read as a success rate (the file's p is 1 - Prob.) and every failure an
    abort at no cost: the file without failure costs or failure transitions."""
    from vaplan.model import parse_task, task_to_dict

    doc = task_to_dict(task.with_values({k: round(1 - v, 6) for k, v in task.parameters() if k.endswith(".p") and v < 1}))
    for node in doc["nodes"].values():
        for key in ("fixed", "autonomous", "manual"):
            if key in node:
                for g in node[key].get("groups", [node[key]]):
                    g.pop("failure_to", None)
                    g.pop("failure_cost", None)
    return parse_task(doc)


def test_success_rates_with_aborts_come_near_table_5_2(examples_dir):
    """README: read as success rates with every failure an abort at 0 s, the thesis reading puts the
    all-autonomous level within the rounding of Table 5.1's times of 50.7 s and the minimum near
    42.2 s, with other plans: Table 5.2 is not reproduced."""
    task = _as_printed(vaplan.load_task(examples_dir / "disinfection.yaml"))
    res = vaplan.levels(task, semantics="thesis")
    assert [round(c, 1) for c in res.costs] == [53.3, 45.8, 42.5, 42.4, 42.4, 42.5, 43.7, 51.5]
    assert [lv.switched for lv in res.levels[1:]] == ["P3", "P4", "P6", "P1", "P7", "P5", "P2"]
    assert res.optimal_level == 4 and ties_at(res.costs, 3, 4)
    # the rounding of the seven times (+-0.5 s) moves the all-autonomous cost by up to half the sum
    # of the reach probabilities of the modules it runs
    reach = vaplan.expected_cost(task.with_values({p: 1.0 for p, _ in task.parameters()
                                                   if p.endswith(".cost") and "autonomous" in p
                                                   and task.get(p) > 0}), task.switchable,
                                 semantics="thesis").expected_cost
    assert abs(res.costs[-1] - TABLE_5_2[-1]) <= 0.5 * reach <= 1.4
    low = vaplan.levels(_as_printed(vaplan.load_task(examples_dir / "disinfection_low_performer.yaml")),
                        semantics="thesis")
    assert [round(c, 1) for c in low.costs] == [48.6, 41.6, 37.8, 37.5, 37.5, 37.5, 36.9, 51.5]
    assert all(a < b for a, b in zip(low.costs[:-1], res.costs[:-1], strict=True))


def ties_at(costs, *levels) -> bool:
    best = min(costs)
    return all(abs(costs[lv] - best) < 0.05 for lv in levels)


def test_the_reset_fitted_to_table_6_3(examples_dir):
    """README: with the reset as the one free constant (5.5 s), the thesis reading comes within
    0.9 s of Table 6.3's third trial at every level (in vaplan's order, level = 6 - A_L)."""
    task = vaplan.load_task(examples_dir / "bin_picking_uncluttered.yaml")
    fitted = task.with_values({p: 5.5 for p, v in task.parameters() if p.endswith("failure_cost") and v > 0})
    res = vaplan.levels(fitted, semantics="thesis")
    assert [round(c, 1) for c in res.costs] == [14.7, 13.1, 11.6, 11.6, 13.1, 16.0]
    published = [row[4] for row in TABLE_6_3][::-1]
    assert max(abs(a - b) for a, b in zip(res.costs, published, strict=True)) < 0.9
    assert res.optimal_level == 3  # the text's A_L = 3
    cluttered = vaplan.load_task(examples_dir / "bin_picking_cluttered.yaml")
    pub = [row[4] for row in TABLE_6_4][::-1]
    for c in (1.0, 5.0, 10.0, 13.0, 20.0, 40.0):
        t = cluttered.with_values({p: c for p, v in cluttered.parameters() if p.endswith("failure_cost") and v > 0})
        costs = vaplan.levels(t, semantics="thesis").costs
        assert max(abs(a - b) for a, b in zip(costs, pub, strict=True)) > 3.0


@pytest.mark.parametrize("name,low,high", [("bin_picking_uncluttered", 0.3175, 0.5184),
                                           ("bin_picking_cluttered", 0.0882, 0.4032)])
def test_one_pass_success_range(examples_dir, name, low, high):
    """README: one pass of a pick succeeds with probability 0.32-0.52 (uncluttered; a manual P1 skips
    P3, so 0.8 * 0.9 * 0.9 * 0.8) or 0.09-0.40 (cluttered), over all plans: the thesis reading's
    P(goal), where every failure ends the pick."""
    task = vaplan.load_task(examples_dir / f"{name}.yaml")
    sw = task.switchable
    ps = [vaplan.expected_cost(task, [s for s, on in zip(sw, bits, strict=True) if on], semantics="thesis").success_probability
          for bits in itertools.product((0, 1), repeat=len(sw))]
    assert min(ps) == pytest.approx(low, abs=5e-5) and max(ps) == pytest.approx(high, abs=5e-5)
    if name == "bin_picking_uncluttered":
        assert high == pytest.approx(0.8 * 0.9 * 0.9 * 0.8, abs=5e-5)


# Table 5.2 / 5.4: the plan of each printed level, subtasks P1..P7 (1 = autonomous)
PLANS_5_2 = ["0000001", "0000101", "1000101", "1000111", "1010111", "1110111", "1111111"]
PLANS_5_4 = ["1000000", "1000100", "1000101", "1000111", "1010111", "1011111", "1111111"]


@pytest.mark.parametrize("plans", [PLANS_5_2, PLANS_5_4])
def test_level_k_of_tables_5_2_and_5_4_has_k_autonomous_subtasks(plans):
    """README: vaplan's level numbering is the thesis' in Ch. 5 (level 0, all manual, not printed);
    each printed level adds one subtask to the one before it (a ladder)."""
    for k, plan in enumerate(plans, start=1):
        assert plan.count("1") == k
        if k > 1:
            assert all(a <= b for a, b in zip(plans[k - 2], plan, strict=True))


def test_ch_6_optima_in_the_text_and_the_tables():
    """README: the text's optima name Table 6.3's printed levels; Table 6.4's minimum is at printed
    level 2 in every trial, which is the text's A_L = 5 only if the table runs the other way."""
    pred = [[row[2 * t] for row in TABLE_6_3] for t in range(3)]
    assert [p.index(min(p)) + 1 for p in pred] == [4, 3, 3]  # text: trial 1 A_L = 4 (12.1), then 3
    assert pred[0][2:4] == [12.4, 12.1]  # "A_L = 3 has a cost of 12.4s, and A_L = 4 has a cost of 12.1s"
    pred = [[row[2 * t] for row in TABLE_6_4] for t in range(3)]
    assert [p.index(min(p)) + 1 for p in pred] == [2, 2, 2]
    assert [7 - (p.index(min(p)) + 1) for p in pred] == [5, 5, 5]  # reversed: the text's A_L = 5
    assert all(p[4] >= 20.1 for p in pred)  # printed level 5 costs 20.1-23.5 s


def test_published_level_costs_are_below_one_pass():
    """Table 5.2's all-autonomous cost and Table 6.3's level-6 cost are below the time of a single
    pass through the autonomous modules of Tables 5.1 / 6.2: not expected times to finish."""
    assert TABLE_5_2[-1] < 24 + 17 + 13 + 15 + 24 + 11 + 21
    assert TABLE_6_3[-1][4] < 5.4 + 2.8 + 4.9 + 4.1 + 1.9


def test_the_p_one_millionth_robot_is_never_optimal(examples_dir):
    task = vaplan.load_task(examples_dir / "bin_picking_cluttered.yaml")
    tiny = task.with_values({"nodes.select.autonomous.next[0].p": 0.000001})
    best = vaplan.optimum(tiny)
    assert "P3" not in best.autonomous and round(best.expected_cost, 1) == 42.2
    assert vaplan.expected_cost(tiny, ["P1", "P3", "P4", "P5"]).expected_cost > 5e7
    # under the thesis reading that robot fails fast: its plan is the optimum
    thesis = vaplan.optimum(tiny, semantics="thesis")
    assert thesis.autonomous == ("P1", "P3", "P4", "P5") and round(thesis.expected_cost, 1) == 13.0
    assert thesis.success_probability == pytest.approx(2.352e-7, rel=1e-3)


@pytest.mark.parametrize("name,finish_convex,thesis_convex", [
    ("pick_and_place_vap", True, True), ("pick_with_resets", True, True)])
def test_the_illustrative_examples(examples_dir, name, finish_convex, thesis_convex):
    """README: the illustrative examples' thesis optimum is all autonomous (their robot fails fast);
    their finish optimum is interior; greedy gap 0 in both readings."""
    task = vaplan.load_task(examples_dir / f"{name}.yaml")
    fin, th = vaplan.levels(task), vaplan.levels(task, semantics="thesis")
    assert fin.convex is finish_convex and th.convex is thesis_convex
    assert 0 < fin.optimal_level < len(fin.levels) - 1
    assert th.optimal_level == len(th.levels) - 1
    for res, sem in ((fin, "finish"), (th, "thesis")):
        assert vaplan.optimum(task, semantics=sem).expected_cost == pytest.approx(res.optimal.expected_cost)


def _readme_row(start: str) -> list[str]:
    import pathlib

    text = (pathlib.Path(__file__).resolve().parent.parent / "README.md").read_text(encoding="utf-8")
    line = next(ln for ln in text.splitlines() if ln.startswith(f"| {start}"))
    return [c.strip() for c in line.strip("|").split("|")]


def test_readme_counting_rows_quote_the_published_tables():
    """README, "Counted the thesis' way": the published columns are Table 6.2 as the uncluttered
    example file has it, and Tables 2.1-2.3 as the Ch. 2 experiment's PUBLISHED has them, whose
    fixed-mode optima the operators' rule finds."""
    import re

    from vaplan.sim.picking.ch2_experiment import PUBLISHED, choose

    cells = _readme_row("Table 6.2, uncluttered")
    auto, manual = (re.findall(r"\d\.\d+", part) for part in cells[1].split(";"))
    import pathlib

    task = vaplan.load_task(pathlib.Path(__file__).resolve().parent.parent / "examples" / "bin_picking_uncluttered.yaml")
    nodes = {"P1": ("xy_auto", "xy"), "P2": ("roll_first",) * 2, "P3": ("select",) * 2, "P4": ("height_second",) * 2,
             "P5": ("grasp",) * 2}
    for i, (a, m) in enumerate(nodes.values()):
        assert float(auto[i]) == task.nodes[a].modes["autonomous"].groups[0].outcomes[0].p
        assert float(manual[i]) == task.nodes[m].modes["manual"].groups[0].outcomes[0].p
    cells = _readme_row("Tables 2.1-2.3")
    optima, faults = cells[1].split(";")
    order = ("single", "multi", "cluttered")
    assert [int(x) for x in re.findall(r"\d+", optima.replace("A_L", ""))] == [PUBLISHED[s]["favoured"] for s in order]
    assert [float(x) / 100 for x in re.findall(r"\d+", faults)] == [PUBLISHED[s]["vap_faults"] for s in order]
    assert [choose({a + 1: (PUBLISHED[s]["failure"][a], PUBLISHED[s]["time"][a]) for a in range(6)}, tolerance=0.0)
            for s in order] == [PUBLISHED[s]["favoured"] for s in order]
