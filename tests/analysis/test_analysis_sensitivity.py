"""Sensitivity intervals against brute force on small tasks; the handover query; the CLI shape."""

from __future__ import annotations

import json
import math
import pathlib

import numpy as np
import pytest

import vaplan
from vaplan.analysis import handover_threshold, sensitivity
from vaplan.analysis.synth import random_task
from vaplan.cli import main

EXAMPLES = pathlib.Path(vaplan.__file__).parent / "examples"


def _gap(task, plan) -> float:
    """E(plan) - E(optimum), relative."""
    e = vaplan.expected_cost(task, plan).expected_cost
    o = vaplan.optimum(task, method="exhaustive").expected_cost
    return (e - o) / max(abs(o), 1.0)


def _check(task):
    res = sensitivity(task)
    assert res.plan == vaplan.optimum(task).autonomous
    for p in res.parameters:
        assert p.low <= p.value <= p.high
        hi = p.high if math.isfinite(p.high) else p.value * 3 + 10
        for x in np.linspace(p.low, hi, 6)[1:-1]:
            assert _gap(task.with_values({p.path: float(x)}), res.plan) <= 1e-7, (p, x)
        span = max(p.high - p.low if math.isfinite(p.high) else 1.0, 1e-6)
        if p.flips_high:
            x = p.high + 1e-3 * span
            assert _gap(task.with_values({p.path: x}), res.plan) > 1e-9, (p, x)
        if p.flips_low:
            x = p.low - min(1e-3 * span, p.low / 2)
            assert x > 0 and _gap(task.with_values({p.path: x}), res.plan) > 1e-9, (p, x)
    return res


@pytest.mark.parametrize("seed,one,grouped", [(0, True, 0.0), (1, False, 0.4), (2, True, 0.4), (5, False, 0.0)])
def test_sensitivity_matches_brute_force_random(seed, one, grouped):
    _check(random_task(10, 3, seed=seed, one_node_per_subtask=one, grouped_fraction=grouped))


def test_sensitivity_disinfection_and_ranking():
    task = vaplan.load_task(EXAMPLES / "disinfection.yaml")
    res = _check(task)
    assert res.optimal_level == vaplan.levels(task).optimal_level
    ranked = res.ranking()
    assert ranked and all(a.relative_margin <= b.relative_margin for a, b in zip(ranked, ranked[1:], strict=False))
    # a p's range ends at 1 - (the other p of its group)
    p = res["nodes.track.autonomous.next[0].p"]
    assert p.high <= 1.0 and p.low >= 0.0


def test_handover_threshold_flips_to_autonomous():
    task = vaplan.load_task(EXAMPLES / "disinfection.yaml")
    path = "nodes.coverage.autonomous.next[0].p"
    assert "P7" not in vaplan.optimum(task).autonomous
    th = handover_threshold(task, path)
    assert th.threshold is not None and th.threshold > th.value and "P7" in th.plan
    just_below = task.with_values({path: th.threshold - 1e-4})
    just_above = task.with_values({path: min(1.0, th.threshold + 1e-4)})
    assert "P7" not in vaplan.optimum(just_below).autonomous
    assert "P7" in vaplan.optimum(just_above).autonomous


def test_sensitivity_cli_json(capsys, tmp_path):
    # a task with loops: the plan's E and success probability, and where it stops finishing
    assert main(["sensitivity", str(EXAMPLES / "disinfection.yaml"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc) == {"plan", "optimal_level", "parameters", "expected_cost", "success_probability"}
    assert doc["plan"] == list(vaplan.optimum(vaplan.load_task(EXAMPLES / "disinfection.yaml")).autonomous)
    added = {"low_end", "high_end", "margin", "relative_margin", "defaulted"}  # additions, nothing removed
    assert all(set(p) - {"flips_to"} == {"path", "value", "low", "high", "stops_finishing_low", "stops_finishing_high"}
               | added for p in doc["parameters"])
    # an acyclic file keeps its JSON as it was
    flat = tmp_path / "flat.yaml"
    vaplan.write_task(random_task(8, 3, seed=4), flat)
    assert main(["sensitivity", str(flat), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc) == {"plan", "optimal_level", "parameters"}
    assert all(set(p) - {"flips_to"} == {"path", "value", "low", "high"} | added for p in doc["parameters"])


def test_sensitivity_cli_bad_file(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("format: vaplan/1\nname: x\nstart: a\nnodes: {a: {goal: tru}}\n")
    assert main(["sensitivity", str(bad), "--json"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()  # two problems: a line each, then the count
    assert len(lines) == 3 and all(ln.startswith("vaplan: error: ") and "bad.yaml" in ln for ln in lines)
    assert lines[-1].endswith("bad.yaml: 2 problems")


def _strict(text: str):
    def refuse(name):
        raise ValueError(f"non-standard JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


def test_sensitivity_cli_json_is_strict_and_unbounded_is_null(capsys):
    path = EXAMPLES / "disinfection.yaml"
    assert main(["sensitivity", str(path), "--json"]) == 0
    doc = _strict(capsys.readouterr().out)
    res = sensitivity(vaplan.load_task(path))
    unbounded = [p.path for p in res.parameters if math.isinf(p.high)]
    assert unbounded, "the example has costs with no upper flip"
    by_path = {p["path"]: p for p in doc["parameters"]}
    for path_ in unbounded:
        assert by_path[path_]["high"] is None
    assert all(p["high"] is None or isinstance(p["high"], float | int) for p in doc["parameters"])
    with pytest.raises(ValueError):
        _strict('{"high": Infinity}')


def test_handover_on_a_manual_parameter_moves_in_the_robots_favour(tmp_path, capsys):
    """A manual module getting slower (or less sure) hands its subtask over: the answer agrees with
    the sensitivity table's interval end for the same parameter."""
    from vaplan.testing import TOY_TASKS, toy_task

    task = toy_task("pick")
    for path in ("nodes.take.manual.cost", "nodes.take.manual.next[0].p"):
        th = handover_threshold(task, path)
        row = sensitivity(task)[path]
        end = row.high if path.endswith("cost") else row.low
        assert th.threshold == pytest.approx(end) and "grasp" in th.plan
    f = tmp_path / "pick.yaml"
    f.write_text(TOY_TASKS["pick"])
    assert main(["sensitivity", str(f), "--handover", "nodes.take.manual.cost"]) == 0
    want = handover_threshold(task, "nodes.take.manual.cost").threshold
    assert f"-> {want:.4g} " in capsys.readouterr().out
