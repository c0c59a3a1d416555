"""The engine's kernels: the internal API the planners and the analysis package call.

The kernels work on the flat arrays of one :class:`~vaplan.engine.CompiledTask`. The sweeps take
those arrays as one named structure, their first argument ``t``: a
:class:`~vaplan.engine.KernelArrays` (``ct.arrays``); small helpers take only the arrays they read.
Each runs compiled by Numba on big tasks and as plain Python on small ones, with the same bits
(:mod:`vaplan.engine._jit`). The kernels:

- the acyclic sweeps (``evaluate``, ``evaluate_subset``, ``relaxed``, ``relaxed_subset``,
  ``success``, both at once ``evaluate_success``, the ladder's ``ladder_step_fast`` /
  ``score_candidates_full`` / ``batch_rows`` / ``affected_csr`` / ``between_csr``, ...), and the
  group rule ``chosen_group`` / ``ties`` (one tie tolerance, ``REL_TIE``);
- the analysis kernels (the online ladder rows, directional derivatives, batch sampling);
- the loop solver: ``loop_evaluate`` (E, P and the group followed, on graphs with loops) and
  ``loop_relaxed`` (the per-node relaxation on loops, the branch-and-bound bound);
- the graph cut at the start (``restart_cut``, ``restart_layout``, ``restart_values``) and the
  ladder's candidate scores on any graph (``ladder_scorer``, ``affected_sets``).

New kernels elsewhere (the optimum's search) are written with ``kernel`` (and ``prange``, ``array_work``
for a call's size) the same way.

Not a stable public API: names may change with the engine; the public functions are those of
:mod:`vaplan.engine`. The other compiled code of vaplan is the optimum's branch-and-bound search
(``planners/optimum.py``, built on these sweeps), the fast JSON loader (``model/_fastkernels.py``)
and the trial store's row hash (``data/_hash.py``).
"""

from vaplan.engine._batch import (  # noqa: F401
    ancestors,
    eval_dir,
    eval_rows,
    group_constants,
    ladder_build_lean,
    ladder_rows_build,
    ladder_rows_costs,
    ladder_rows_update,
    ladder_update_lean,
    sample_costs,
)
from vaplan.engine._compiled import CompiledTask, KernelArrays, compile_task  # noqa: F401
from vaplan.engine._cut import CUT_MARGIN, restart_cut, restart_layout, restart_values  # noqa: F401
from vaplan.engine._jit import array_work, kernel, kernel_mode, prange, prefer_compiled  # noqa: F401
from vaplan.engine._kernels import (  # noqa: F401
    REL_TIE,
    affected_csr,
    batch_rows,
    between_csr,
    chosen_group,
    evaluate,
    evaluate_subset,
    evaluate_success,
    exhaustive,
    group_value,
    ladder_step_fast,
    ladder_success,
    reachable,
    reachable_any,
    relaxed,
    relaxed_subset,
    score_candidates_full,
    success,
    success_nodes,
    ties,
    visit_probabilities,
)
from vaplan.engine._scorer import LadderScorer, affected_sets, ladder_scorer  # noqa: F401
from vaplan.engine._ssp import evaluate_full as loop_evaluate  # noqa: F401
from vaplan.engine._ssp import relaxed as loop_relaxed  # noqa: F401
