"""The kernels run as plain Python on small tasks and compiled on big ones: the same bits either way,
and a small task never imports Numba."""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vaplan
from vaplan.engine import compile_task, evaluate_costs, evaluate_plan, kernel_mode
from vaplan.engine import kernels as K
from vaplan.testing import random_layered_dict, tasks

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
ROOT = pathlib.Path(__file__).resolve().parents[2]


def _everything(task, plan) -> dict:
    """Every engine and planner result of ``task``, exactly (floats as their bits)."""
    ct = compile_task(task)
    E, P = evaluate_plan(ct, plan)
    out = {"E": E.tobytes(), "P": P.tobytes(), "E only": evaluate_costs(ct, plan).tobytes()}
    out["levels"] = json.dumps(vaplan.levels(task).to_dict())
    out["naive"] = json.dumps(vaplan.levels(task, method="naive").to_dict())
    for method in ("auto", "branch_and_bound", "exhaustive"):
        out[method] = json.dumps(vaplan.optimum(task, method).to_dict())
    if ct.cyclic:
        E, choice, reach = K.loop_relaxed(ct, np.full(len(ct.switchable), -1, np.int8))
    else:
        E, choice = np.empty(ct.n_nodes), np.empty(ct.n_nodes, np.int8)
        K.relaxed(ct.arrays, np.full(len(ct.switchable), -1, np.int8), E, choice)
    out["relaxed"] = (E.tobytes(), choice.tobytes())
    return out


def _in_mode(mode: str, task, plan) -> dict:
    with kernel_mode(mode):
        try:
            return _everything(task, plan)
        except vaplan.PlanError as exc:  # numerically singular loops: both modes must say so
            return {"error": str(exc)}


def _both(task, plan) -> tuple[dict, dict]:
    return _in_mode("python", task, plan), _in_mode("compiled", task, plan)


def _plan(task, data) -> np.ndarray:
    k = len(task.switchable)
    return np.array(data.draw(st.lists(st.integers(0, 1), min_size=k, max_size=k)), np.int8)


@SETTINGS
@given(task=tasks(max_nodes=10, group_prob=0.3), data=st.data())
def test_python_and_compiled_kernels_agree_bit_for_bit(task, data):
    a, b = _both(task, _plan(task, data))
    assert a == b


@SETTINGS
@given(task=tasks(max_nodes=10, group_prob=0.3, loop_prob=0.4), data=st.data())
def test_python_and_compiled_loop_solver_agree_bit_for_bit(task, data):
    a, b = _both(task, _plan(task, data))
    assert a == b


def test_a_small_task_never_imports_numba():
    """The bundled examples' cost, ladder and optimum run without loading Numba."""
    code = """
import pathlib, sys
import vaplan
for f in sorted(pathlib.Path(vaplan.__file__).parent.joinpath("examples").glob("*.yaml")):
    task = vaplan.load_task(f)
    vaplan.expected_cost(task, task.switchable[:1])
    vaplan.levels(task)
    vaplan.optimum(task)
print("numba" in sys.modules)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={"PYTHONPATH": str(ROOT / "src"), "VAPLAN_KERNELS": "auto", "PATH": ""})
    assert out.stdout.strip() == "False", out.stderr


def test_importing_the_engine_does_not_import_numba():
    code = "import sys, vaplan, vaplan.engine, vaplan.engine.kernels, vaplan.planners; print('numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={"PYTHONPATH": str(ROOT / "src"), "PATH": ""})
    assert out.stdout.strip() == "False", out.stderr


def test_a_big_call_runs_compiled():
    task = vaplan.parse_task(random_layered_dict(3, n_nodes=3000, width=100, n_subtasks=5), warn=False)
    ct = compile_task(task)
    with kernel_mode("auto"):
        evaluate_costs(ct, np.zeros(len(ct.switchable), np.int8))
    assert K.evaluate.is_compiled


def test_an_unknown_mode_is_refused():
    with pytest.raises(ValueError, match="unknown kernel mode"), kernel_mode("fast"):
        pass
