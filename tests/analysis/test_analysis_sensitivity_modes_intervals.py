"""Optimality intervals and the handover threshold over every modes plan, against a plain
reference: the optimum re-found by brute force (every plan of the product of the modes priced by
``expected_cost(modes=...)``) at sampled values of the parameter."""

from __future__ import annotations

import itertools
import math

from hypothesis import HealthCheck, given, settings

import vaplan
from vaplan.analysis._modes_sensitivity import modes_handover, modes_intervals
from vaplan.errors import PlanError
from vaplan.model import choices
from vaplan.planners.modes import mode_optimum
from vaplan.testing import modes_tasks

SETTINGS = settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def every_plan(task):
    ch = choices(task)
    return [dict(zip(ch, combo, strict=True)) for combo in itertools.product(*ch.values())]


def moved(task, path, value):
    try:
        return task.with_values({path: value})
    except PlanError:
        return None


def gap(task, plan) -> tuple[float, float]:
    """(E of ``plan``, the brute-force optimum) on ``task``."""
    es = [vaplan.expected_cost(task, modes=q).expected_cost for q in every_plan(task)]
    return vaplan.expected_cost(task, modes=plan).expected_cost, min(es)


def optimal(task, plan, slack: float = 1e-7) -> bool:
    mine, best = gap(task, plan)
    return math.isfinite(mine) and mine <= best + slack * max(1.0, abs(best))


def check(task):
    best = mode_optimum(task)
    plan = dict(best["modes"])
    paths = [p for p, _ in task.parameters()][:12]
    ivs = modes_intervals(task, paths=paths, plan=plan)
    assert len(ivs) == (len(paths) if math.isfinite(best["expected_cost"]) else 0)
    for iv in ivs:
        p = iv.interval
        assert p.low <= p.value <= p.high
        hi = p.high if math.isfinite(p.high) else p.value + 10 * max(1.0, abs(p.value))
        for f in (0.02, 0.5, 0.98):  # inside: the plan stays optimal
            t = moved(task, p.path, p.low + f * (hi - p.low))
            if t is not None:
                assert optimal(t, plan), (p, f)
        for side, end, sgn in (("low", p.low, -1.0), ("high", p.high, 1.0)):
            if not (p.flips_low if side == "low" else p.flips_high):
                continue
            t = moved(task, p.path, end + sgn * 1e-4 * max(1.0, abs(end)))
            if t is None:
                continue
            mine, best = gap(t, plan)  # just past a flip another plan is cheaper
            assert best < mine, (p, side)
            to = iv.flips_to[side]
            assert math.isclose(vaplan.expected_cost(t, modes=to).expected_cost, best, rel_tol=1e-6), (p, side)


@SETTINGS
@given(modes_tasks(max_nodes=6, group_prob=0.3))
def test_modes_intervals_against_brute_force(task):
    check(task)


@SETTINGS
@given(modes_tasks(max_nodes=6, group_prob=0.3, loop_prob=0.3))
def test_modes_intervals_against_brute_force_with_loops(task):
    check(task)


@SETTINGS
@given(modes_tasks(max_nodes=6, group_prob=0.2, loop_prob=0.2))
def test_modes_handover_against_brute_force(task):
    ch = choices(task)
    for path, _ in list(task.parameters())[:8]:
        node = task.nodes[task._locate(path)[0]]
        if node.subtask not in ch:
            continue
        h = modes_handover(task, path)
        tops = {m for m, d in task.modes.items() if d == 1.0}
        if h["threshold"] is None:
            continue
        assert task.modes[h["modes"][node.subtask]] == 1.0 and h["modes"][node.subtask] in tops
        if h["threshold"] == h["value"]:
            assert task.modes[dict(mode_optimum(task)["modes"])[node.subtask]] == 1.0
            continue
        s = 1.0 if h["threshold"] > h["value"] else -1.0
        past = moved(task, path, h["threshold"] + s * 1e-4 * max(1.0, abs(h["threshold"])))
        if past is not None:  # just past the threshold the optimum (by brute force) runs it at degree 1
            mine, best = gap(past, h["modes"])
            assert mine <= best + 1e-7 * max(1.0, abs(best)), (path, h)
        for f in (0.25, 0.5, 0.9):  # before it, no optimum runs it at degree 1
            t = moved(task, path, h["value"] + f * (h["threshold"] - h["value"]))
            if t is None:
                continue
            es = {tuple(q.items()): vaplan.expected_cost(t, modes=q).expected_cost for q in every_plan(t)}
            best = min(es.values())
            winners = [dict(q) for q, e in es.items() if e <= best + 1e-9 * max(1.0, abs(best))]
            assert any(task.modes[q[node.subtask]] < 1.0 for q in winners), (path, h, f)


def test_the_graded_example_by_hand():
    """README's graded example: the optimum runs P1 autonomous (1 + 0.1 x 20 + 0.9 x 2 = 4.8) and
    P6 assisted; P1 manual (5 + 2 = 7) takes over when its cost drops below 5 - 2.2 = 2.8."""
    task = vaplan.loads_task("""
name: graded
modes: {manual: 0, assisted: 0.5, autonomous: 1}
start: a
subtasks: {P1: detect, P6: cover}
nodes:
  a: {subtask: P1, autonomous: {cost: 1, next: [{to: b, p: 0.9}], failure_cost: 20},
      manual: {cost: 5, next: [{to: b, p: 1}]}}
  b: {subtask: P6, manual: {cost: 4, next: [{to: g, p: 1}]}, assisted: {cost: 2, next: [{to: g, p: 1}]}}
  g: {goal: true}
""")
    (iv,) = modes_intervals(task, paths=["nodes.a.manual.cost"])
    assert math.isclose(iv.interval.low, 2.8, rel_tol=1e-8) and iv.interval.flips_low
    assert iv.flips_to["low"] == {"P1": "manual", "P6": "assisted"}
    # P1's autonomous p: 1 + (1 - p) 20 + 2 p = 21 - 18 p against 7: optimal down to p = 7/9
    (iv,) = modes_intervals(task, paths=["nodes.a.autonomous.next[0].p"])
    assert math.isclose(iv.interval.low, 7 / 9, rel_tol=1e-8) and iv.interval.high == 1.0
    h = modes_handover(task, "nodes.b.assisted.cost")  # P6 has no degree-1 mode at b: never
    assert h["threshold"] is None


GRADED = """
name: graded
units: s
modes: {manual: 0, assisted: 0.5, autonomous: 1}
start: a
subtasks: {P1: detect, P6: cover}
nodes:
  a: {subtask: P1, autonomous: {cost: 1, next: [{to: b, p: 0.9}], failure_cost: 20, failure_to: a},
      manual: {cost: 5, next: [{to: b, p: 1}]}}
  b: {subtask: P6, manual: {cost: 4, next: [{to: g, p: 1}]}, assisted: {cost: 2, next: [{to: g, p: 1}]},
      autonomous: {cost: 3, next: [{to: g, p: 0.8}], failure_cost: 1, failure_to: b}}
  g: {goal: true}
"""


def test_the_cli_on_a_modes_file_intervals_handover_plot_and_dask(capsys, tmp_path):
    import json

    from vaplan.cli import main

    f = tmp_path / "graded.yaml"
    f.write_text(GRADED)
    task = vaplan.load_task(str(f))
    assert main(["sensitivity", str(f), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    want = [iv.to_dict() for iv in modes_intervals(task)]
    assert doc["parameters"] == json.loads(json.dumps(want)) and doc["modes_plans"]
    assert main(["sensitivity", str(f), "--json", "--local", "sync"]) == 0  # the jobs on Dask: the same
    assert json.loads(capsys.readouterr().out) == doc
    png = tmp_path / "t.png"
    assert main(["sensitivity", str(f), "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert png.stat().st_size > 1000 and "flips the exact optimum over every plan" in out
    path = "nodes.b.autonomous.cost"
    assert main(["sensitivity", str(f), "--handover", path, "--json"]) == 0
    h = json.loads(capsys.readouterr().out)
    assert h == json.loads(json.dumps(modes_handover(task, path)))
    assert h["threshold"] is not None and h["modes"]["P6"] == "autonomous" and h["threshold"] < 3
    assert main(["sensitivity", str(f), "--handover", "nodes.b.autonomus.cost"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"vaplan: error: {f}: --handover: ") and err.count("\n") == 1
