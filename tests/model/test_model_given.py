"""Which parameters a file writes: every other parameter of its task holds the format's default."""

from __future__ import annotations

import json
import random

from hypothesis import given, settings
from hypothesis import strategies as st

from vaplan.model import given_parameters, load_task
from vaplan.testing import random_task_dict

OPTIONAL = ("cost", "failure_cost")


def _drop(doc: dict, rng: random.Random) -> set[str]:
    """Remove optional keys at random; return the paths of the parameters still written."""
    kept = set()
    for nid, node in doc["nodes"].items():
        for mname in ("autonomous", "manual", "fixed"):
            mode = node.get(mname)
            if mode is None:
                continue
            base = f"nodes.{nid}.{mname}"
            groups = [(f"{base}.groups[{i}]", g) for i, g in enumerate(mode["groups"])] if "groups" in mode \
                else [(base, mode)]
            if "cost" in mode and rng.random() < 0.5:
                del mode["cost"]
            if "cost" in mode:
                kept.add(f"{base}.cost")
            for gbase, g in groups:
                if "failure_cost" in g and rng.random() < 0.5:
                    del g["failure_cost"]
                if "failure_cost" in g:
                    kept.add(f"{gbase}.failure_cost")
                for i, o in enumerate(g["next"]):
                    if "cost" in o and rng.random() < 0.5:
                        del o["cost"]
                    kept.update(f"{gbase}.next[{i}].{k}" for k in ("p", "cost") if k in o)
    return kept


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), group_prob=st.sampled_from([0.0, 0.5]))
def test_given_parameters_are_the_written_ones_and_the_rest_are_defaults(tmp_path_factory, seed, group_prob):
    doc = random_task_dict(seed, n_nodes=8, n_subtasks=3, group_prob=group_prob)
    kept = _drop(doc, random.Random(seed))
    path = tmp_path_factory.mktemp("given") / "t.json"
    path.write_text(json.dumps(doc))
    task = load_task(path, warn=False)
    got = given_parameters(path)
    assert got == kept
    for p, value in task.parameters():
        if p not in got:
            assert value == 0.0, p
