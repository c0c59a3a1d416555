"""Thesis diagnostics (Ch. 3.4, Tables 5.5/5.6): hand-computed values, envelope properties, the
robustness arithmetic of Table 5.6, operator spread from a real trial store, disagreement with the
exact optimum, and the CLI."""

from __future__ import annotations

import json
import math
import pathlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import vaplan
from vaplan.analysis.diagnostics import _envelope, diagnostics, module_cost, robustness_condition
from vaplan.cli import main
from vaplan.testing import random_chain_task

EXAMPLES = pathlib.Path(vaplan.__file__).parent / "examples"

CHAIN = """
format: vaplan/1
name: chain
units: s
start: a
subtasks: {PA: a, PB: b, PC: c}
nodes:
  a: {subtask: PA, autonomous: {cost: 2, next: [{to: b, p: 0.9}], failure_cost: 10},
                   manual: {cost: {ma}, next: [{to: b, p: 0.95}], failure_cost: 10}}
  b: {subtask: PB, autonomous: {cost: 4, next: [{to: c, p: 0.5}], failure_cost: 20},
                   manual: {cost: {mb}, next: [{to: c, p: 0.99}], failure_cost: 20}}
  c: {subtask: PC, autonomous: {cost: 1, next: [{to: G, p: 0.8}], failure_cost: 5},
                   manual: {cost: {mc}, next: [{to: G, p: 0.9}], failure_cost: 5}}
  G: {goal: true}
"""


def _chain(ma=6.0, mb=5.0, mc=3.0):
    text = CHAIN.replace("{ma}", str(ma)).replace("{mb}", str(mb)).replace("{mc}", str(mc))
    return vaplan.loads_task(text, source="chain")


def _strict(text):
    def refuse(name):
        raise ValueError(name)

    return json.loads(text, parse_constant=refuse)


def test_module_costs_by_hand_and_order():
    task = _chain()
    d = diagnostics(task)
    lv = vaplan.levels(task)
    assert d.order == tuple(lv.levels[j].switched for j in range(1, 4))
    by_hand = {  # cost + (1 - p) * failure_cost
        ("PA", "autonomous"): 2 + 0.1 * 10, ("PA", "manual"): 6 + 0.05 * 10,
        ("PB", "autonomous"): 4 + 0.5 * 20, ("PB", "manual"): 5 + 0.01 * 20,
        ("PC", "autonomous"): 1 + 0.2 * 5, ("PC", "manual"): 3 + 0.1 * 5,
    }
    for p in d.points:
        assert p.mu_a == pytest.approx(by_hand[(p.subtask, "autonomous")])
        assert p.mu_m == pytest.approx(by_hand[(p.subtask, "manual")])
    # the fit is the least-squares polynomial through the points (3 points, degree 2: exact)
    assert np.allclose(d.fit_at([p.mu_a for p in d.points]), [p.mu_m for p in d.points])
    # mu' is numpy's discrete derivative of mu(A_j) in the greedy order
    assert [r.mu_prime for r in d.balance] == pytest.approx(np.gradient([p.mu_a for p in d.points]).tolist())
    # without operator data the Eq. 3.36 right-hand side is unknown, not made up
    assert d.spread_source == "none" and all(r.rhs is None for r in d.balance) and d.closest_level is None


def test_balance_with_operator_files_matches_formula():
    task = _chain()
    ops = {"ana": _chain(6, 5, 3), "bo": _chain(9, 4, 3.5), "cy": _chain(7, 8, 2)}
    d = diagnostics(task, operators=ops)
    lv = vaplan.levels(task)
    K = len(d.order)
    deltas = []
    for j, s in enumerate(d.order):
        vals = [module_cost(t, s, "manual", lv.levels[j].autonomous) for t in ops.values()]
        deltas.append(float(np.std(vals, ddof=1)))
        assert d.points[j].delta_mu == pytest.approx(deltas[-1])
    for L, row in enumerate(d.balance, start=1):
        fit = float(d.fit_at(d.points[L - 1].mu_a))
        rhs = d.points[L - 1].mu_a * math.log(fit) * sum(deltas[L:])
        assert row.rhs == pytest.approx(rhs)
        assert row.difference == pytest.approx(abs(row.mu_prime - rhs))
    assert d.balance[K - 1].rhs == 0.0  # empty sum at L = K
    assert d.closest_level == 1 + int(np.argmin([r.difference for r in d.balance]))
    rng = diagnostics(task, operators=ops, spread="range")
    vals0 = [module_cost(t, d.order[0], "manual", ()) for t in ops.values()]
    assert rng.points[0].delta_mu == pytest.approx(max(vals0) - min(vals0))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.1, 100), min_size=1, max_size=12),
       st.sampled_from(["non-increasing", "non-decreasing"]))
def test_envelope_is_the_largest_monotone_minorant(f, direction):
    f = np.array(f)
    env, used = _envelope(f, direction)
    assert used == direction
    assert (env <= f).all()
    d = np.diff(env)
    assert (d <= 0).all() if direction == "non-increasing" else (d >= 0).all()
    # plainly written reference: the largest monotone sequence below f
    ref = []
    for j in range(len(f)):
        ref.append(min(f[: j + 1]) if direction == "non-increasing" else min(f[j:]))
    assert env.tolist() == ref


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(0.1, 100), min_size=2, max_size=10))
def test_auto_direction_needs_the_smaller_reduction(f):
    f = np.array(f)
    env, used = _envelope(f, "auto")
    cost = {d: float(np.sum(np.log(f / _envelope(f, d)[0]))) for d in ("non-increasing", "non-decreasing")}
    assert cost[used] <= min(cost.values()) + 1e-9


def test_robustness_arithmetic_reproduces_table_5_6():
    # Table 5.6, average case: the three reduced rows' (1 - r)/r and the last ratio 0.825 -> 0.562
    mu_m = np.array([2, 5, 7.8, 8.4, 9, 15, 18])
    plan_cost = mu_m.sum() / 0.825
    odds = {0: 0.0014, 3: 0.437, 5: 0.151}
    r = np.ones(7)
    for j, o in odds.items():
        r[j] = 1 / (1 + o)
    rows, s, lhs, rhs, verdict = robustness_condition(mu_m, r, plan_cost)
    assert s == 3 and verdict == "holds"
    assert lhs == pytest.approx(0.0014 * 0.437 * 0.151)
    assert rhs == pytest.approx(0.562, abs=1e-3)
    assert [row.odds is not None for row in rows] == [j in odds for j in range(7)]
    assert rows[-1].ratio == pytest.approx(0.825)
    # low performer: four reductions, 0.102 < 1.597
    odds = [0.056, 0.711, 0.696, 3.672]
    r = np.array([1 / (1 + odds[0]), 1, 1 / (1 + odds[1]), 1 / (1 + odds[2]), 1, 1, 1 / (1 + odds[3])])
    rows, s, lhs, rhs, verdict = robustness_condition(mu_m, r, mu_m.sum() / 1.124)
    assert (s, verdict) == (4, "holds") and lhs == pytest.approx(0.102, abs=1e-3) and rhs == pytest.approx(1.597, abs=2e-3)
    # a large reduction fails
    _, _, _, _, verdict = robustness_condition([1.0, 5.0], [1.0, 0.01], 100.0)
    assert verdict == "fails"
    assert robustness_condition([1.0, 2.0], [1.0, 1.0], 3.0)[4] == "monotone"


def test_disagreement_with_exact_optimum_is_reported():
    task = random_chain_task(10, 4, seed=183, one_node_per_subtask=False)
    d = diagnostics(task)
    lv, best = vaplan.levels(task), vaplan.optimum(task)
    gap = lv.levels[lv.optimal_level].expected_cost - best.expected_cost
    assert gap > 1 and d.greedy_gap == pytest.approx(gap)
    assert any("misses the exact optimum" in s for s in d.disagreements)
    assert d.optimum == best


def test_example_agrees_with_optimum_and_says_so():
    d = diagnostics(vaplan.load_task(EXAMPLES / "disinfection.yaml"))
    assert d.greedy_gap == 0.0
    assert not any("misses" in s for s in d.disagreements)
    if not d.mu_prime_monotone or d.verdict == "fails":
        assert any("sufficient, not necessary" in s for s in d.disagreements)


def test_operator_spread_from_a_trial_store_and_cli(tmp_path, capsys):
    from vaplan.data import fit_groups, open_store, synth

    task = vaplan.load_task(EXAMPLES / "disinfection.yaml")
    table = synth(task, trials=240, operators=4, skill_sd=0.4, seed=3)
    db = tmp_path / "trials.db"
    store = open_store(db)
    store.add_table(table)
    store.close()
    d = diagnostics(task, store=db)
    assert d.spread_source == "store"
    # reference: fit each operator and take the std of their manual module costs
    fits = fit_groups(task, table, by=["operator"], warn=False, n_boot=200)
    lv = vaplan.levels(task)
    for j, p in enumerate(d.points):
        vals = []
        for name, fr in fits.items():
            if name == "all":
                continue
            seen = {(m.node, m.mode) for m in fr.modes if m.observed}
            nodes = [n for n in task.nodes_of[p.subtask] if "manual" in task.nodes[n].modes]
            if all((n, "manual") in seen for n in nodes):
                vals.append(module_cost(fr.task, p.subtask, "manual", lv.levels[j].autonomous))
        assert p.operators == len(vals)
        if len(vals) >= 2:
            assert p.delta_mu == pytest.approx(float(np.std(vals, ddof=1)))
        else:
            assert p.delta_mu is None
    assert any(p.delta_mu for p in d.points)
    png = tmp_path / "fh.png"
    assert main(["diagnostics", str(EXAMPLES / "disinfection.yaml"), "--store", str(db), "--json",
                 "--plot", str(png)]) == 0
    doc = _strict(capsys.readouterr().out)
    assert doc["heuristic"] is True and doc["spread_source"] == "store"
    assert len(doc["eq_3_36"]["rows"]) == len(task.switchable)
    assert doc["robustness"]["verdict"] in ("monotone", "holds", "fails")
    assert png.stat().st_size > 1000 and png.read_bytes()[:4] == b"\x89PNG"
    assert main(["diagnostics", str(EXAMPLES / "disinfection.yaml")]) == 0
    out = capsys.readouterr().out
    assert "Table 5.5" in out and "Table 5.6" in out


def test_diagnostics_cli_bad_input(tmp_path, capsys):
    assert main(["diagnostics", str(EXAMPLES / "disinfection.yaml"), "--store", str(tmp_path / "none.db")]) == 2
    err = capsys.readouterr().err
    assert "none.db" in err and len(err.strip().splitlines()) == 1
    bad = tmp_path / "bad.yaml"
    bad.write_text("format: vaplan/1\nname: x\nstart: a\nnodes: {a: {goal: tru}}\n")
    assert main(["diagnostics", str(bad)]) == 2
    assert "bad.yaml" in capsys.readouterr().err
    assert main(["diagnostics", str(EXAMPLES / "disinfection.yaml"), "--degree", "-1"]) == 2
    assert capsys.readouterr().err.strip().endswith("--degree: degree must be an integer >= 0, got -1")
