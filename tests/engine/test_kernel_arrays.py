"""The one structure the kernels take: :class:`vaplan.engine.KernelArrays`."""

from __future__ import annotations

import dataclasses

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vaplan.engine import KernelArrays, compile_task, evaluate_plan
from vaplan.engine import kernels as K
from vaplan.testing import tasks

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(task=tasks())
def test_fields_are_the_compiled_tasks_arrays_by_name(task):
    ct = compile_task(task)
    for name, arr in zip(KernelArrays._fields, ct.arrays, strict=True):
        assert arr is getattr(ct, name), name


@SETTINGS
@given(task=tasks(), data=st.data())
def test_arrays_of_a_patched_copy_are_its_own(task, data):
    ct = compile_task(task)
    k = len(ct.switchable)
    plan = np.array(data.draw(st.lists(st.integers(0, 1), min_size=k, max_size=k)), np.int8)
    scale = data.draw(st.floats(0.0, 4.0))
    patched = dataclasses.replace(ct, mode_cost=ct.mode_cost * scale)
    assert patched.arrays.mode_cost is patched.mode_cost
    E = np.empty(ct.n_nodes)
    K.evaluate(ct.arrays._replace(mode_cost=patched.mode_cost), plan, E)
    np.testing.assert_array_equal(E, evaluate_plan(patched, plan)[0])
    K.evaluate(ct.arrays, plan, E)
    np.testing.assert_array_equal(E, evaluate_plan(ct, plan)[0])
