"""The engine's compiled kernels: the internal API the planners and the analysis package call.

The engine's Numba kernels work on the flat arrays of one :class:`~vaplan.engine.CompiledTask`.
The sweeps take those arrays as one named structure, their first argument ``t``: a
:class:`~vaplan.engine.KernelArrays` (``ct.arrays``); small
helpers take only the arrays they read. The kernels:

- the acyclic sweeps (``evaluate``, ``evaluate_subset``, ``relaxed``, ``success``, both at once
  ``evaluate_success``, the ladder's ``ladder_step_fast`` / ``score_candidates_full`` /
  ``affected_csr`` / ``between_csr``, ...), and
  the group rule ``chosen_group`` / ``ties`` (one tie tolerance, ``REL_TIE``);
- the analysis kernels (the online ladder rows, directional derivatives, batch sampling);
- the loop solver: ``loop_evaluate`` (E, P and the group followed, on graphs with loops) and
  ``loop_relaxed`` (the per-node relaxation on loops, the branch-and-bound bound).

Not a stable public API: names may change with the engine; the public functions are those of
:mod:`vaplan.engine`. The other compiled code of vaplan is the optimum's branch-and-bound search
(``planners/optimum.py``, built on these sweeps), the fast JSON loader (``model/_fastkernels.py``)
and the trial store's row hash (``data/_hash.py``).
"""

from vaplan.engine._batch import *  # noqa: F403
from vaplan.engine._batch import (  # noqa: F401
    ancestors,
    eval_dir,
    eval_rows,
    ladder_build_lean,
    ladder_rows_build,
    ladder_rows_costs,
    ladder_rows_update,
    ladder_update_lean,
    relaxed_subset,
    sample_costs,
)
from vaplan.engine._compiled import CompiledTask, KernelArrays, compile_task, has_loop  # noqa: F401
from vaplan.engine._kernels import *  # noqa: F403
from vaplan.engine._kernels import REL_TIE, chosen_group, group_value, success, ties  # noqa: F401
from vaplan.engine._loops import evaluate_full as loop_evaluate  # noqa: F401
from vaplan.engine._loops import relaxed as loop_relaxed  # noqa: F401
