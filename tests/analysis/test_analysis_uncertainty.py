"""Uncertainty: posterior sampling follows the annotations; propagation equals the core engine."""

from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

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
    task = vaplan.load_task(path)

    def cli(*args):
        assert main(["uncertainty", str(path), "--samples", "200", "--json", *args]) == 0
        return json.loads(capsys.readouterr().out)

    doc = cli()
    assert doc["samples"] == 200
    ladder = vaplan.levels(task).levels
    assert [row["level"] for row in doc["levels"]] == list(range(len(task.switchable) + 1)) == list(range(len(ladder)))
    for row, level in zip(doc["levels"], ladder, strict=True):
        assert sorted(row["autonomous"]) == sorted(level.autonomous)
        point = vaplan.expected_cost(task, level.autonomous).expected_cost  # inside its own 95 % band
        assert row["low"] <= row["median"] <= row["high"] and row["low"] <= point <= row["high"], (row, point)
        assert row["p_finishes"] == 1.0  # no loops: every plan finishes
    assert sum(row["p_optimal"] for row in doc["levels"]) == pytest.approx(1.0)
    # the printed result is the library's for the given --samples and --seed (the default seed is 0)
    assert doc == json.loads(json.dumps(uncertainty(task, samples=200, seed=0).to_dict()))
    other = cli("--seed", "1")
    assert other != doc and other == json.loads(json.dumps(uncertainty(task, samples=200, seed=1).to_dict()))
    assert main(["uncertainty", str(path), "--samples", "0"]) == 2


def _success_reference(ct, mc, gc, op, plan):
    """P(goal) of ``plan`` for one sample, plainly: nodes in evaluation order, each taking its first
    cheapest group (values compared to 1e-9 relative)."""
    E = [0.0] * ct.n_nodes
    P = [0.0] * ct.n_nodes
    for i in range(ct.n_nodes):
        sw = int(ct.switch[i])
        m = int(ct.mode_auto[i] if (sw >= 0 and plan[sw] == 1) else ct.mode_man[i])
        if m < 0:
            P[i] = 1.0
            continue
        vals = []
        for g in range(ct.mode_g0[m], ct.mode_g0[m + 1]):
            outs = range(ct.group_o0[g], ct.group_o0[g + 1])
            vals.append((gc[g] + sum(op[o] * E[ct.out_to[o]] for o in outs),
                         sum(op[o] * P[ct.out_to[o]] for o in outs)))
        low = min(v for v, _ in vals)
        v, p = next((v, p) for v, p in vals if abs(v - low) <= 1e-9 * max(abs(v), abs(low)))
        E[i] = mc[m] + v
        P[i] = p
    return P[ct.start]


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 10_000), grouped=st.sampled_from([0.0, 0.5]))
def test_success_bands_match_a_plain_per_sample_pass(seed, grouped):
    """Each sample's success probability per level equals a plain pass over that sample's arrays."""
    from vaplan.analysis.synth import annotated, random_task
    from vaplan.engine import kernels as AK

    task = annotated(random_task(30, 4, seed=seed, grouped_fraction=grouped))
    res = uncertainty(task, samples=12, seed=seed % 7, chunk=5)
    ct = vaplan.engine.compile_task(task)
    lv = vaplan.levels(task)
    got = []
    for sub, (lo, hi) in enumerate([(0, 5), (5, 10), (10, 12)]):
        mc, op, oc, gf = sample_arrays(task, hi - lo, seed=(seed % 7) * 1_000_003 + sub)
        gc = np.empty((hi - lo, len(ct.group_const)))
        AK.group_constants(op, oc, gf, ct.group_o0, gc)
        for s in range(hi - lo):
            got.append([_success_reference(ct, mc[s], gc[s], op[s], ct.plan_vector(level.autonomous))
                        for level in lv.levels])
    assert res.level_success.shape == (12, len(lv.levels))
    assert np.allclose(res.level_success, np.array(got), rtol=1e-12, atol=1e-12)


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


# -- the posterior of a group: counts, then intervals, then n ---------------------------------------
ALWAYS = """
name: always
start: a
subtasks: {P1: pick}
nodes:
  a:
    subtask: P1
    autonomous: {cost: 1, next: [{to: g, p: 1.0, {k}p_ci: [0.630, 0.997]}], failure_cost: 5, {n}}
    manual: {cost: 4, next: [{to: g, p: 0.9}], failure_cost: 5}
  g: {goal: true}
"""


def _always(counts: bool, n_only: bool = False):
    k = "n: 7, " if counts else ""
    n = "n: 7" if counts or n_only else "x-n: none"
    text = ALWAYS.replace("{k}", k).replace("{n}", n)
    if n_only:
        text = text.replace(", p_ci: [0.630, 0.997]", "")
    return vaplan.loads_task(text)


def test_a_fitted_p_of_one_is_sampled_from_its_interval_not_its_point():
    """7 successes in 7: p = 1.0 with p_ci [0.630, 0.997] (Beta(8, 1)); the success band of the
    plan that runs the module is that interval, not 1.0 / 1.0 / 1.0."""
    from scipy import stats

    task = _always(counts=True)
    res = uncertainty(task, samples=4000, seed=2)
    lo, med, hi = res.success_bands[1]  # level 1: P1 autonomous
    want = stats.beta(8, 1).ppf([0.025, 0.5, 0.975])
    assert np.allclose([lo, med, hi], want, atol=0.02), ([lo, med, hi], want)
    assert res.success_bands[0, 0] == res.success_bands[0, 2] == 1.0 - 0.1  # manual: no annotations


def test_an_interval_without_counts_is_matched_around_its_midpoint():
    task = _always(counts=False)
    _, op, _, _ = sample_arrays(task, 8000, seed=4)
    p = op[:, 0]  # a.autonomous' outcome
    assert abs(p.mean() - (0.630 + 0.997) / 2) < 0.01
    assert abs(p.std() - (0.997 - 0.630) / 3.92) < 0.01
    band = uncertainty(task, samples=2000, seed=1).success_bands[1]
    assert band[0] < 0.7 and band[2] < 1.0


def test_a_count_alone_leaves_room_for_failure():
    """n = 7 and p = 1 without intervals: Jeffreys' 0.5 on the failure, Beta(7.5, 0.5)."""
    from scipy import stats

    task = _always(counts=False, n_only=True)
    _, op, _, _ = sample_arrays(task, 8000, seed=5)
    want = stats.beta(7.5, 0.5).ppf([0.025, 0.5])
    assert np.allclose(np.quantile(op[:, 0], [0.025, 0.5]), want, atol=0.02)


@settings(max_examples=20, deadline=None)
@given(n=st.integers(1, 60), frac=st.floats(0, 1))
def test_count_posteriors_are_the_fits_intervals(n, frac):
    """One outcome seen k of n times: the sampled p has the quantiles of Beta(1 + k, 1 + n - k),
    whose equal-tailed 95 % interval is what ``vaplan fit`` writes as p_ci."""
    from scipy import stats

    k = int(round(frac * n))
    text = ALWAYS.replace("{k}", f"n: {k}, ").replace("{n}", f"n: {n}").replace("p: 1.0", f"p: {max(k / n, 1e-6)}")
    _, op, _, _ = sample_arrays(vaplan.loads_task(text), 6000, seed=n)
    want = stats.beta(1 + k, 1 + n - k).ppf([0.025, 0.5, 0.975])
    assert np.allclose(np.quantile(op[:, 0], [0.025, 0.5, 0.975]), want, atol=0.025)
