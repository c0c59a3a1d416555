"""Trials recorded by the executive know their task: the store tags them with its name and hash."""

from __future__ import annotations

from vaplan.data import open_store
from vaplan.data.store import task_hash
from vaplan.runtime import Executive, FixedPlan, Success, open_recorder
from vaplan.sim import PolicySpec, simulate
from vaplan.testing import toy_task


def _executive(task, rec):
    ex = Executive(task, FixedPlan(["locate"]), recorder=rec)
    ex.register("locate", autonomous=lambda c: Success("take", 2.0))
    ex.register("grasp", manual=lambda c: Success("G", 5.0))
    return ex


def test_executive_trials_are_tagged_with_their_task(tmp_path):
    pick, chain = toy_task("pick"), toy_task("chain")
    db = tmp_path / "t.db"
    for durability in ("event", "trial"):
        with open_recorder(db, durability=durability) as rec:
            ex = _executive(pick, rec)
            ids = [ex.run_trial(trial_id=f"{durability}-{k}").trial_id for k in range(3)]
            ex.close()
        with open_store(db) as st:
            tags = {r["trial_id"]: r for r in st.trial_tasks()}
        for tid in ids:
            assert tags[tid]["task_name"] == "Pick" and tags[tid]["task_hash"] == task_hash(pick)
    # simulated trials of another task, into the same store: tagged with that task
    with open_recorder(db, durability="trial") as rec:
        res = simulate(chain, PolicySpec("optimal"), trials=40, recorder=rec, workers=1)
    with open_store(db) as st:
        tags = st.trial_tasks()
        n_events = st.count()
    chain_ids = {r["trial_id"] for r in tags if r["task_name"] == chain.name}
    assert len(chain_ids) == 40 and res.trials == 40
    assert {r["task_hash"] for r in tags if r["task_name"] == chain.name} == {task_hash(chain)}
    assert n_events > 40
