"""Uncertainty: posterior sampling follows the annotations; propagation equals the core engine."""

from __future__ import annotations

import json
import pathlib

import numpy as np

import vaplan
from vaplan.analysis import uncertainty
from vaplan.analysis.uncertainty import sample_arrays
from vaplan.cli import main
from vaplan.model import parse_task, task_to_dict

EXAMPLES = pathlib.Path(vaplan.__file__).parent / "examples"


def _annotated(n=20):
    d = task_to_dict(vaplan.load_task(EXAMPLES / "disinfection.yaml"))
    for node in d["nodes"].values():
        for m in node.values():
            if isinstance(m, dict) and "next" in m:
                c = m.get("cost", 0)
                m["n"] = n
                m["cost_ci"] = [c * 0.9, c * 1.1]
    return parse_task(d)


def test_samples_respect_ranges_and_means():
    task = _annotated()
    mc, op, oc, gf = sample_arrays(task, 4000, seed=1)
    assert (op > 0).all() and (op <= 1).all() and (mc >= 0).all()
    ct = vaplan.engine.compile_task(task)
    sums = np.add.reduceat(op, ct.group_o0[:-1], axis=1)
    assert (sums <= 1 + 1e-12).all()
    assert np.allclose(op.mean(axis=0), ct.out_p, atol=0.03)
    assert np.allclose(mc.mean(axis=0), ct.mode_cost, rtol=0.02, atol=1e-9)


def test_propagation_equals_engine_and_summaries():
    task = _annotated()
    res = uncertainty(task, samples=300, seed=3)
    assert abs(res.p_level_optimal.sum() - 1) < 1e-12
    assert abs(sum(res.p_plan_optimal.values()) - 1) < 1e-12
    assert res.expected_regret >= -1e-9
    # re-evaluate a few samples with the core engine
    mc, op, oc, gf = sample_arrays(task, 300, seed=3 * 1_000_003)
    lv = vaplan.levels(task)
    paths = [p for p, _ in task.parameters()]
    from vaplan.analysis._params import ParamIndex

    idx = ParamIndex(task)
    for s in (0, 7):
        values = {}
        for p in paths:
            par = idx[p]
            values[p] = {"cost": mc[s, par.mode], "p": op[s, par.outcome] if par.outcome >= 0 else 0,
                         "outcome_cost": oc[s, par.outcome] if par.outcome >= 0 else 0,
                         "failure_cost": gf[s, par.group] if par.group >= 0 else 0}[par.kind]
        t = task.with_values(values)
        for L, level in enumerate(lv.levels):
            e = vaplan.expected_cost(t, level.autonomous).expected_cost
            assert abs(res.level_costs[s, L] - e) <= 1e-9 * max(1, e)


def test_uncertainty_cli_json(tmp_path, capsys):
    path = tmp_path / "t.yaml"
    vaplan.write_task(_annotated(), path)
    assert main(["uncertainty", str(path), "--samples", "200", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert len(doc["levels"]) == len(vaplan.load_task(path).switchable) + 1
    assert main(["uncertainty", str(path), "--samples", "0"]) == 2


def test_samples_and_chunk_are_checked(tmp_path, capsys):
    import pytest

    from vaplan.errors import InputError

    task = _annotated()
    for kw, error in (({"samples": 0}, "samples must be an integer >= 1, got 0"),
                      ({"chunk": 0}, "chunk must be an integer >= 1, got 0"),
                      ({"samples": 10.5}, "samples must be an integer >= 1, got 10.5")):
        with pytest.raises(InputError) as err:
            uncertainty(task, **kw)
        assert str(err.value) == error
    path = tmp_path / "t.yaml"
    vaplan.write_task(task, path)
    assert main(["uncertainty", str(path), "--chunk", "0"]) == 2
    assert capsys.readouterr().err.strip().endswith(f"{path}: --chunk: chunk must be an integer >= 1, got 0")
