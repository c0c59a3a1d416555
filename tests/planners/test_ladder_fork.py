"""The ladder's thread pool survives a fork: a child process builds levels too (no hang)."""

import multiprocessing as mp

import pytest

import vaplan
from vaplan.engine import _scorer
from vaplan.testing import random_task_dict


def _child(q):
    task = vaplan.parse_task(random_task_dict(7, n_nodes=40, n_subtasks=12, group_prob=0.0), warn=False)
    q.put(vaplan.levels(task).costs.tolist())


def test_levels_in_a_forked_child(monkeypatch):
    monkeypatch.setattr(_scorer, "DENSE_FRACTION", 0.0)  # force the dense scoring path
    task = vaplan.parse_task(random_task_dict(7, n_nodes=40, n_subtasks=12, group_prob=0.0), warn=False)
    here = vaplan.levels(task).costs.tolist()  # creates the pool in this process
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    p = ctx.Process(target=_child, args=(q,))
    p.start()
    p.join(60)
    if p.is_alive():
        p.kill()
        pytest.fail("levels() hung in a forked child")
    assert q.get(timeout=5) == pytest.approx(here)
