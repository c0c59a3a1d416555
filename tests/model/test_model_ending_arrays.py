"""The never-ending-loop checks on the flat arrays (tasks from the fast readers) against their walk
over the Node objects."""

from __future__ import annotations

import pickle

from hypothesis import given, settings
from hypothesis import strategies as st

from vaplan.model import _ending, never_ending_loops, parse_task, trapping_loops
from vaplan.model import _fastkernels as K
from vaplan.testing import random_task_dict


def _can_end_reference(task) -> set[str]:
    """The nodes from which some mode and group reach a goal or an abort (plain fixpoint)."""
    out = {nid for nid, node in task.nodes.items() if node.is_goal or any(
        g.failure_to is None and g.failure_probability > 0 for m in node.modes.values() for g in m.groups)}
    while True:
        more = {nid for nid, node in task.nodes.items() if nid not in out and any(
            any(o.to in out for o in g.outcomes) or (g.failure_to in out and g.failure_probability > 0)
            for m in node.modes.values() for g in m.groups)}
        if not more:
            return out
        out |= more


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 12), k=st.integers(1, 4),
       group_prob=st.sampled_from([0.0, 0.4]), loop_prob=st.sampled_from([0.0, 0.3, 0.7, 1.0]))
def test_the_array_checks_agree_with_the_walk(seed, n, k, group_prob, loop_prob):
    doc = random_task_dict(seed, n_nodes=n, n_subtasks=k, group_prob=group_prob, loop_prob=loop_prob)
    task = parse_task(doc, warn=False)  # Node objects: the checks walk them
    back = pickle.loads(pickle.dumps(task))  # arrays: the checks use the kernels first
    a = _ending._arrays(back)
    assert _ending._arrays(task) is None and a is not None
    ends = K.can_end(a.kind, a.node_m0, a.mode_g0, a.group_o0, a.out_to, a.group_to, a.group_fail)
    assert {a.ids[d] for d in range(len(a.ids)) if ends[d]} == _can_end_reference(task)
    forever = K.may_loop_forever(a.kind, a.node_m0, a.mode_g0, a.group_o0, a.out_to, a.out_p, a.group_to,
                                 a.group_fail)
    assert forever == _ending._may_loop_forever(task, _ending._all_moves(task))
    assert never_ending_loops(back) == never_ending_loops(task)
    assert [t.describe() for t in trapping_loops(back)] == [t.describe() for t in trapping_loops(task)]
