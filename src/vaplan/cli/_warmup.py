"""``vaplan warm-up``: compile every kernel signature the command line uses, once, into Numba's cache.

The engine's kernels are compiled by Numba on first use and kept in its on-disk cache
(``cache=True``: next to the installed sources, or in ``NUMBA_CACHE_DIR``). A fresh environment
would pay the compilation in its first ``levels``, ``optimum`` or ``cost`` of a big task; ``make
install`` runs this command, and ``pip`` users run it once after installing.

It runs the commands' computations with every kernel compiled (:func:`vaplan.engine.kernel_mode`)
on a set of small tasks that reach every path the commands take: the bundled examples (groups,
repeated subtasks, a restart loop), random tasks with and without loops (retries in place, restarts
to the start, general cycles), each plan search method, both readings of the file, the sensitivity,
uncertainty and online analyses, the compiled JSON reader and the trial store's row hash. Kernel signatures depend on argument
types only, never on sizes, so a small task compiles what a big one uses.
"""

from __future__ import annotations

import contextlib
import time
import warnings
from collections.abc import Callable, Iterator
from typing import Any

__all__ = ["warm_up", "warm_up_tasks", "compiled_signatures"]


def warm_up_tasks() -> Iterator[tuple[str, object]]:
    """The tasks :func:`warm_up` runs on: ``(name, Task)`` pairs."""
    import pathlib

    import numpy as np

    import vaplan
    from vaplan.testing import random_chain_task, random_task_dict

    examples = pathlib.Path(vaplan.__file__).parent / "examples"
    for path in sorted(examples.glob("*.yaml")):
        yield path.name, vaplan.load_task(path, warn=False)
    shapes: tuple[dict[str, Any], ...] = ({}, {"group_prob": 0.5}, {"loop_prob": 0.3},
                                          {"loop_prob": 0.6, "group_prob": 0.4}, {"n_subtasks": 2, "fixed_prob": 0.4})
    for seed, kw in enumerate(shapes):
        doc = random_task_dict(seed, n_nodes=14, **kw)
        yield f"random {seed}", vaplan.parse_task(doc, warn=False)
    chain = random_chain_task(30, 6, seed=1, one_node_per_subtask=True, grouped_fraction=0.3)
    yield "chain", chain
    yield "chain, repeated subtasks", random_chain_task(30, 4, seed=2, grouped_fraction=0.3)
    # restarts to the start and retries in place (the cut graph's closed forms)
    d = vaplan.model.task_to_dict(chain)
    rng = np.random.default_rng(3)
    for nid, node in d["nodes"].items():
        for m in node.values():
            if isinstance(m, dict) and "next" in m:
                r = rng.random()
                if r < 0.3:
                    m["failure_to"] = chain.start
                elif r < 0.6:
                    m["failure_to"] = nid
    yield "chain with restarts and retries", vaplan.parse_task(d, warn=False)


def _quietly(fn: Callable[..., object], *args: Any, **kwargs: Any) -> None:
    """Run ``fn(*args, **kwargs)``; a task a method does not apply to raises a VaplanError, which is
    fine here."""
    from vaplan.errors import VaplanError

    with contextlib.suppress(VaplanError):
        fn(*args, **kwargs)


def _exercise(task) -> None:
    """Every computation a command of the command line runs on ``task``."""
    import numpy as np

    import vaplan
    from vaplan.analysis import OnlinePlanner, sensitivity, uncertainty

    for semantics in ("finish", "thesis"):
        _quietly(vaplan.levels, task, semantics=semantics, with_optimum="auto")
        _quietly(vaplan.expected_cost, task, task.switchable[:1], semantics=semantics)
        _quietly(vaplan.vap, task, semantics=semantics)
    _quietly(vaplan.levels, task, method="naive")
    for method in ("auto", "bellman", "branch_and_bound", "exhaustive"):
        _quietly(vaplan.optimum, task, method=method)
    _quietly(sensitivity, task)
    _quietly(uncertainty, task, samples=8, chunk=4)

    def online() -> None:
        planner = OnlinePlanner(task)
        paths = [p for p, _ in task.parameters() if p.endswith(".cost")]
        if paths:
            planner.update([(paths[0], float(np.float64(task.get(paths[0]))) * 1.1 + 0.1)])
        planner.levels()
        planner.optimum()

    _quietly(online)


def _fast_reader(task) -> None:
    """The compiled JSON reader (``load_task`` takes it for big plain JSON files)."""
    import json

    from vaplan.model import task_to_dict
    from vaplan.model._fast import fast_load_json

    data = json.dumps(task_to_dict(task)).encode()
    _quietly(fast_load_json, data, source="<warm-up>", warn=False)


def _row_hash() -> None:
    """The trial store's row hash (``trials``, ``fit``: every imported row is hashed)."""
    import numpy as np

    from vaplan.data._hash import murmur3_128

    murmur3_128(b"warm-up row", np.array([0, 4, 11], np.int64))


def compiled_signatures() -> int:
    """How many compiled signatures the kernels loaded in this process hold (engine kernels and the
    JSON reader's)."""
    import sys

    from vaplan.engine._jit import Kernel

    n = 0
    seen: set[int] = set()
    for name, mod in list(sys.modules.items()):
        if not name.startswith("vaplan.") or mod is None:
            continue
        for obj in list(vars(mod).values()):
            if id(obj) in seen:
                continue
            seen.add(id(obj))
            if isinstance(obj, Kernel):
                n += len(obj._jit.signatures) if obj.is_compiled else 0
            elif type(obj).__name__ == "CPUDispatcher":
                n += len(obj.signatures)
    return n


def warm_up(report: Callable[[str], None] | None = None) -> dict:
    """Compile (or load from Numba's cache) every kernel signature the command line uses.

    Parameters
    ----------
    report : callable, optional
        Called with one line per task as it is done.

    Returns
    -------
    dict
        ``seconds`` (wall time), ``tasks`` (how many) and ``signatures`` (compiled kernel
        signatures loaded in this process).
    """
    from vaplan.engine import kernel_mode

    t0 = time.perf_counter()
    n = 0
    with warnings.catch_warnings(), kernel_mode("compiled"):
        warnings.simplefilter("ignore")
        for name, task in warm_up_tasks():
            t = time.perf_counter()
            _exercise(task)
            if name == "chain":
                _fast_reader(task)
                _row_hash()
            n += 1
            if report is not None:
                report(f"{name}: {time.perf_counter() - t:.2f} s")
    return {"seconds": time.perf_counter() - t0, "tasks": n, "signatures": compiled_signatures()}
