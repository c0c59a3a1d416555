"""Fitting (both attributions, retries, recovery rows, flags), coverage of intervals, compare."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

import vaplan
from vaplan.cli import main
from vaplan.data import fit, synth
from vaplan.data.compare import compare
from vaplan.errors import VaplanWarning


def _events(rows):
    import pyarrow as pa

    from vaplan.data.schema import arrow_schema

    base = dict(operator="ana", condition="", trial_index=1, subtask="", next_node="", level=None, plan="", features=None)
    full = [{**base, **r} for r in rows]
    return pa.Table.from_pylist(full, schema=arrow_schema())


def _mode(res, path):
    return next(m for m in res.modes if m.path == path)


LOG = [  # trial 1: S ok, a manual retry then ok, b manual fault.  trial 2: S ok, a manual ok, b manual -> G
    dict(trial_id="1", node="S", mode="fixed", start=0, end=1, result="success", next_node="a"),
    dict(trial_id="1", node="a", subtask="A", mode="manual", start=1, end=4, result="retry"),
    dict(trial_id="1", node="a", subtask="A", mode="manual", start=4, end=9, result="success", next_node="b"),
    dict(trial_id="1", node="b", subtask="B", mode="manual", start=9, end=13, result="fault"),
    dict(trial_id="1", node="b", subtask="", mode="recovery", start=13, end=20, result="success"),
    dict(trial_id="2", node="S", mode="fixed", start=0, end=1, result="success", next_node="a"),
    dict(trial_id="2", node="a", subtask="A", mode="manual", start=1, end=7, result="success", next_node="b"),
    dict(trial_id="2", node="b", subtask="B", mode="manual", start=7, end=9, result="success", next_node="G"),
]


def test_local_attribution_counts(chain_task):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", VaplanWarning)
        res = fit(chain_task, _events(LOG))
    a = _mode(res, "nodes.a.manual")
    assert a.n == 2 and a.groups[0][0].p == 1.0 and a.cost == pytest.approx((3 + 5 + 6) / 2)  # retry folded
    b = _mode(res, "nodes.b.manual")
    assert b.n == 2 and [o.k for o in b.groups[0]] == [1, 0] and b.groups[0][0].p == 0.5
    assert b.failure_cost == (7.0,) and b.recovery_rows == 1  # measured from the recovery row
    assert _mode(res, "nodes.a.autonomous").observed is False  # never run: skeleton kept, flagged
    t = res.task
    assert t.nodes["a"].modes["autonomous"].annotations["observed"] is False
    assert t.nodes["a"].modes["autonomous"].cost == 5
    ann = t.nodes["b"].modes["manual"].groups[0].outcomes[0].annotations
    assert ann["n"] == 1 and 0 < ann["p_ci"][0] < 0.5 < ann["p_ci"][1] < 1
    assert t.nodes["b"].modes["manual"].groups[0].outcomes[1].p == pytest.approx(1e-6)
    assert t.nodes["a"].modes["manual"].groups[0].failure_cost == 10  # no recovery: skeleton


def test_retry_as_failure_and_thesis(chain_task):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", VaplanWarning)
        r = fit(chain_task, _events(LOG), retry_as_failure=True)
        th = fit(chain_task, _events(LOG), attribution="thesis")
    a = _mode(r, "nodes.a.manual")
    assert a.n == 3 and a.groups[0][0].k == 2 and a.cost == pytest.approx(14 / 3)
    # thesis: trial 1 faulted, so S, a (both rows) and b of trial 1 all count as failures
    assert _mode(th, "nodes.S.fixed").groups[0][0].k == 1 and _mode(th, "nodes.S.fixed").n == 2
    ta = _mode(th, "nodes.a.manual")
    assert ta.n == 3 and ta.groups[0][0].k == 1
    assert _mode(th, "nodes.b.manual").groups[0][0].k == 1


def test_thin_and_unobserved_warn(chain_task):
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        res = fit(chain_task, _events(LOG), min_n=5)
    msgs = [str(w.message) for w in got if issubclass(w.category, VaplanWarning)]
    assert any("thin data" in m and "nodes.a.manual (n=2)" in m for m in msgs)
    assert any("never observed" in m and "nodes.a.autonomous" in m for m in msgs)
    assert res.warnings and "thin data" in res.task.nodes["a"].modes["manual"].annotations["note"]


def test_coverage_of_intervals_over_seeds(chain_task):
    """About 95% of the credible/bootstrap intervals hold the true value (100 seeds)."""
    truth_p = {("a", "autonomous"): [0.7], ("a", "manual"): [0.6], ("b", "autonomous"): [0.8], ("b", "manual"): [0.5, 0.4]}
    truth_c = {("a", "autonomous"): 5, ("a", "manual"): 8, ("b", "autonomous"): 3, ("b", "manual"): 4}
    hit_p, hit_c = [], []
    for seed in range(100):
        tb = synth(chain_task, trials=80, seed=seed)
        res = fit(chain_task, tb, n_boot=300, seed=seed, warn=False)
        for m in res.modes:
            key = (m.node, m.mode)
            if key in truth_p and m.n > 0:
                for o, p in zip(m.groups[0], truth_p[key], strict=True):
                    hit_p.append(o.p_ci[0] <= p <= o.p_ci[1])
                hit_c.append(m.cost_ci[0] <= truth_c[key] <= m.cost_ci[1])
    cov_p, cov_c = np.mean(hit_p), np.mean(hit_c)
    assert len(hit_p) > 400 and 0.92 <= cov_p <= 0.985, cov_p
    assert 0.88 <= cov_c <= 0.985, cov_c


def test_fit_recovers_disinfection_parameters():
    task = vaplan.load_task(vaplan.__path__[0] + "/examples/disinfection.yaml")
    tb = synth(task, trials=3000, seed=9, recovery=True)
    res = fit(task, tb, warn=False)
    m = _mode(res, "nodes.align.manual")
    g = task.nodes["align"].modes["manual"].groups[0]
    assert m.groups[0][0].p_ci[0] <= g.outcomes[0].p <= m.groups[0][0].p_ci[1]
    assert abs(m.failure_cost[0] - g.failure_cost) < 2
    assert m.failure_to == g.failure_to  # where the process went after each failure


def test_compare_converges(chain_task):
    small = compare(chain_task, synth(chain_task, trials=90, seed=1, levels="all"))
    big = compare(chain_task, synth(chain_task, trials=6000, seed=1, levels="all"))
    assert [lv.level for lv in big.levels] == [0, 1, 2]
    for lv in big.levels:
        assert abs(lv.measured - lv.predicted) < 4 * lv.stderr
    assert abs(big.average_error) < 0.02
    assert max(lv.stderr for lv in big.levels) < min(lv.stderr for lv in small.levels)


def test_cli_fit_by_where_and_compare_json(tmp_path, chain_path, chain_task, capsys):
    db = str(tmp_path / "s.db")
    assert main(["trials", "synth", chain_path, "--trials", "300", "--operators", "2", "--seed", "2",
                 "--levels", "all", "--recovery", "--store", db]) == 0
    assert main(["fit", chain_path, "--store", db, "--by", "operator", "-o", str(tmp_path / "out")]) == 0
    files = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert files == ["all.yaml", "op1.yaml", "op2.yaml"]
    for f in files:
        vaplan.load_task(tmp_path / "out" / f)
    assert main(["fit", chain_path, "--store", db, "--where", "operator=op1", "-o", str(tmp_path / "one.yaml")]) == 0
    one = vaplan.load_task(tmp_path / "one.yaml")
    assert one.nodes["a"].modes["manual"].annotations["observed"] is True
    capsys.readouterr()
    assert main(["compare", chain_path, "--store", db, "--json", "--plot", str(tmp_path / "c.png")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"levels", "average_error", "task", "units"}  # keys are only ever added
    assert set(out["levels"][0]) == {"level", "predicted", "measured", "n", "stderr", "success_probability",
                                     "measured_success"}
    assert sum(lv["n"] for lv in out["levels"]) == 300 and (tmp_path / "c.png").stat().st_size > 1000
    assert main(["fit", chain_path, "--store", db, "--where", "colour=red", "-o", str(tmp_path / "x.yaml")]) == 2
