"""`vaplan warm-up`: after it, the commands' computations on a big task compile no kernel signature."""

from __future__ import annotations

import json

import vaplan
from vaplan.cli import main
from vaplan.cli._warmup import compiled_signatures
from vaplan.engine import kernels as K
from vaplan.testing import random_chain_task


def test_warm_up_compiles_what_the_commands_use(capsys):
    assert main(["warm-up", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc) == {"seconds", "tasks", "signatures"}
    assert doc["tasks"] >= 10 and doc["signatures"] == compiled_signatures() > 0
    assert K.evaluate.is_compiled and K.evaluate_success.is_compiled
    before = compiled_signatures()
    # a task big enough for the compiled kernels (auto mode), with groups: what levels/optimum/cost run
    task = random_chain_task(2000, 30, seed=4, one_node_per_subtask=True, grouped_fraction=0.2)
    vaplan.levels(task, with_optimum="auto")
    vaplan.optimum(task)
    vaplan.expected_cost(task, task.switchable[:3])
    assert compiled_signatures() == before  # nothing new: every signature was there
