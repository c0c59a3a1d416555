"""Core planner benchmarks: engine, loader, greedy ladder, exact optimum.

Targets on the 2-core machine:
- one E(start) on a layered random graph of 1,000,000 nodes (~4.5 outcomes each) <= 0.2 s, and >= 10x
  faster than Storm's build + solve on the same graph (stormpy, same run);
- loading that graph from JSON <= 10 s, peak memory <= 4 GB (measured in a child process);
- the greedy ladder on 10,000 nodes with K = 100 subtasks repeated at several (4) nodes <= 1 s, with
  the ratio to the naive Alg. 3.1 (every candidate re-evaluated on the whole graph);
- exact optimum: K = 40 unique subtasks on 1,000 nodes <= 0.1 s; K = 24 repeated subtasks on 200 nodes
  <= 10 s (ratio to exhaustive search).

``VAPLAN_BENCH_NODES`` shrinks the million-node graph for a quick run. Generated graphs are cached
in ``bench-results/`` (gitignored).
"""

from __future__ import annotations

import json
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time
import warnings

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parent.parent
CACHE = ROOT / "bench-results"
BIG = int(os.environ.get("VAPLAN_BENCH_NODES", "1000000"))


def _median(fn, repeats: int = 5) -> float:
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def _row(name, median, target, baseline=None, ratio=None, note=""):
    return {"benchmark": name, "median_s": median, "target": target, "baseline": baseline, "ratio": ratio, "note": note}


def _big_graph() -> pathlib.Path:
    from vaplan.testing import write_layered_json

    CACHE.mkdir(exist_ok=True)
    path = CACHE / f"layered_{BIG}.json"
    if not path.exists():
        write_layered_json(path, n_nodes=BIG, width=1000, n_subtasks=100, seed=1)
    return path


_LOAD_CHILD = """
import resource, sys, time, warnings
warnings.simplefilter("ignore")
t = time.perf_counter()
import vaplan
task = vaplan.load_task(sys.argv[1])
dt = time.perf_counter() - t
print(dt, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)
"""


def _drn(ct) -> str:
    """The all-manual plan of a compiled task as Storm's explicit DRN format (DTMC, state rewards =
    expected one-step cost; single-group modes only)."""
    n = ct.n_nodes
    fail = n
    lines = ["@type: DTMC", "@parameters", "", "@reward_models", "cost", "@nr_states", str(n + 1), "@nr_choices",
             str(n + 1), "@model"]
    for i in range(n):
        m = ct.mode_man[i]
        label = " init" if i == ct.start else ""
        if m < 0:
            lines += [f"state {i} [0]{label} done", "\taction 0", f"\t\t{i} : 1"]
            continue
        g = ct.mode_g0[m]
        o0, o1 = ct.group_o0[g], ct.group_o0[g + 1]
        reward = float(ct.mode_cost[m] + ct.group_const[g])
        probs: dict[int, float] = {}
        for o in range(o0, o1):
            probs[int(ct.out_to[o])] = probs.get(int(ct.out_to[o]), 0.0) + float(ct.out_p[o])
        rest = 1.0 - sum(probs.values())
        if rest > 0:
            probs[fail] = rest
        lines.append(f"state {i} [{reward!r}]{label}")
        lines.append("\taction 0")
        lines += [f"\t\t{t} : {p!r}" for t, p in probs.items()]
    lines += [f"state {fail} [0] done", "\taction 0", f"\t\t{fail} : 1"]
    return "\n".join(lines) + "\n"


def bench_engine_and_load() -> list[dict]:
    import vaplan
    from vaplan.engine import compile_task, evaluate_vector

    path = _big_graph()
    size = path.stat().st_size
    out = subprocess.run([sys.executable, "-c", _LOAD_CHILD, str(path)], capture_output=True, text=True, check=True)
    load_s, rss = (float(x) for x in out.stdout.split())
    rows = [_row(f"load JSON {BIG:,} nodes ({size / 1e6:.0f} MB)", load_s, "<= 10 s, <= 4 GB", None, None,
                 f"peak RSS {rss / 2**30:.2f} GB (child process, one run)")]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        task = vaplan.load_task(path)
    ct = compile_task(task)
    plan = np.zeros(len(task.switchable), np.int8)
    evaluate_vector(task, plan)  # warm the compiled kernel
    ours = _median(lambda: evaluate_vector(task, plan), 7)
    rows.append(_row(f"E(start), {ct.n_nodes:,} nodes, {len(ct.out_to):,} outcomes", ours, "<= 0.2 s"))
    try:
        import stormpy
    except ImportError:  # pragma: no cover
        return rows
    with tempfile.TemporaryDirectory() as tmp:
        drn = pathlib.Path(tmp) / "m.drn"
        drn.write_text(_drn(ct))
        prop = stormpy.parse_properties('R{"cost"}=? [ F "done" ]')

        def storm():
            model = stormpy.build_model_from_drn(str(drn))
            res = stormpy.model_checking(model, prop[0])
            return res.get_value(model.initial_states[0])

        t0 = time.perf_counter()
        value = storm()
        storm_s = time.perf_counter() - t0
        storm_s = statistics.median([storm_s] + [_median(storm, 1) for _ in range(2)])
    E = evaluate_vector(task, plan)
    agree = abs(value - E[ct.start]) <= 1e-6 * max(1, abs(value))
    rows.append(_row("Storm build (DRN) + solve, same graph", storm_s, ">= 10x slower than ours", "ours",
                     storm_s / ours, f"values agree: {agree} ({value:.6g} vs {E[ct.start]:.6g})"))
    return rows


def bench_ladder() -> list[dict]:
    import vaplan
    from vaplan.testing import write_layered_json

    CACHE.mkdir(exist_ok=True)
    rows = []
    for label, kw in (("4 nodes each, nearby stages", {"nodes_per_subtask": 4}),
                      ("every node labelled, random (worst case)", {})):
        path = CACHE / f"ladder_{'banded' if kw else 'random'}.json"
        if not path.exists():
            write_layered_json(path, n_nodes=10_000, width=100, n_subtasks=100, seed=2, **kw)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            task = vaplan.load_task(path)
        vaplan.levels(task)
        vaplan.levels(task, method="naive")
        inc = _median(lambda t=task: vaplan.levels(t), 5)
        naive = _median(lambda t=task: vaplan.levels(t, method="naive"), 3)
        a, b = vaplan.levels(task), vaplan.levels(task, method="naive")
        same = [lv.switched for lv in a.levels] == [lv.switched for lv in b.levels]
        rows.append(_row(f"VAP+ ladder, 10k nodes, K=100 ({label})", inc, "<= 1 s", "naive Alg. 3.1",
                         naive / inc, f"naive {naive:.3g} s; same ladder: {same}"))
    return rows


def _unique_task(n_nodes: int, k: int, seed: int):
    """A random DAG whose ``k`` subtasks each label one switchable node; the rest are fixed steps."""
    import vaplan
    from vaplan.testing import random_task_dict

    doc = random_task_dict(seed, n_nodes=n_nodes, n_subtasks=1, fixed_prob=0.0, single_mode_prob=0.0, group_prob=0.1)
    rng = np.random.default_rng(seed)
    ids = [nid for nid, nd in doc["nodes"].items() if "subtask" in nd]
    chosen = set(rng.choice(len(ids), size=k, replace=False).tolist())
    subs = {}
    for j, nid in enumerate(ids):
        nd = doc["nodes"][nid]
        if j in chosen:
            nd["subtask"] = f"s{len(subs)}"
            subs[nd["subtask"]] = ""
        else:
            doc["nodes"][nid] = {"fixed": nd["manual"]}
    doc["subtasks"] = subs
    return vaplan.parse_task(doc, warn=False)


def _repeated_task(n_nodes: int, k: int, seed: int):
    import vaplan
    from vaplan.testing import random_task_dict

    doc = random_task_dict(seed, n_nodes=n_nodes, n_subtasks=k, fixed_prob=0.3, single_mode_prob=0.0, group_prob=0.1)
    return vaplan.parse_task(doc, warn=False)


def bench_optimum() -> list[dict]:
    import vaplan

    rows = []
    t40 = _unique_task(1000, 40, 3)
    vaplan.optimum(t40)
    med = _median(lambda: vaplan.optimum(t40), 7)
    rows.append(_row("optimum, K=40 unique, 1,000 nodes (bellman)", med, "<= 0.1 s", None, None,
                     f"method {vaplan.optimum(t40).method}; exhaustive would be 2^40 plans"))
    t24 = _repeated_task(200, 24, 4)
    bb = vaplan.optimum(t24)
    med = _median(lambda: vaplan.optimum(t24), 3)
    t0 = time.perf_counter()
    ex = vaplan.optimum(t24, method="exhaustive")
    ex_s = time.perf_counter() - t0
    agree = abs(bb.expected_cost - ex.expected_cost) <= 1e-9 * max(1, abs(ex.expected_cost))
    rows.append(_row("optimum, K=24 repeated, 200 nodes (branch_and_bound)", med, "<= 10 s", "exhaustive (2^24)",
                     ex_s / med, f"{bb.nodes_explored} B&B nodes; exhaustive {ex_s:.3g} s; agree: {agree}"))
    return rows


def run() -> list[dict]:
    return bench_ladder() + bench_optimum() + bench_engine_and_load()


if __name__ == "__main__":
    for r in run():
        print(json.dumps(r))
