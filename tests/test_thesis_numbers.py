"""The published thesis numbers: the checks that hold (README, "Thesis vs vaplan"), and ours."""

from __future__ import annotations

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


@pytest.mark.parametrize("name,costs,opt,convex", [
    ("disinfection", [371.3, 327.2, 327.2, 327.2, 334.2, 365.7, 962.8, 3505.9], 3, True),
    ("disinfection_low_performer", [8636.5, 1335.3, 935.3, 643.5, 643.5, 643.5, 1303.8, 3505.9], 5, True),
    ("bin_picking_uncluttered", [32.5, 29.5, 26.6, 26.6, 29.4, 60.2], 3, True),
    ("bin_picking_cluttered", [44.5, 42.2, 42.2, 57.1, 82.4, 192.3], 2, True),
])
def test_our_numbers_in_the_readme_table(examples_dir, name, costs, opt, convex):
    task = vaplan.load_task(examples_dir / f"{name}.yaml")
    res = vaplan.levels(task)
    assert [round(c, 1) for c in res.costs] == costs
    assert res.optimal_level == opt and res.convex is convex
    assert 0 < res.optimal_level < len(res.levels) - 1  # optimum in the interior
    assert vaplan.optimum(task).expected_cost == pytest.approx(res.optimal.expected_cost)  # greedy gap 0
    # every failure goes somewhere: each plan of the ladder finishes with probability 1
    assert all(vaplan.expected_cost(task, lv.autonomous).success_probability == pytest.approx(1.0)
               for lv in res.levels)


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
