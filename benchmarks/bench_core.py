"""Core planner benchmarks: engine, loader, greedy ladder, exact optimum.

Targets on the 2-core machine:
- one E(start) on a layered random graph of 1,000,000 nodes (~4.5 outcomes each) <= 5x a NumPy pass
  over the same arrays and >= 50x faster than Storm's build + solve on the same graph with Storm's
  fastest solver setting that agrees to 1e-9 (stormpy, same run); E and P together <= 1.3x E alone;
- loading that graph from JSON <= 5 s, peak memory <= 4 GB (measured in a child process; bench_load has
  the rows with baselines, loops and the binary form);
- the greedy ladder on 10,000 nodes with K = 100 <= 0.5 s warm, for subtasks repeated at 4 nearby
  nodes, for every node labelled by a random subtask and for that with 2 outcome groups per mode,
  with the ratio to the naive Alg. 3.1 (every candidate re-evaluated on the whole graph, same run)
  and the CPU seconds (what the machine's load changes least);
- exact optimum: K = 40 unique subtasks on 1,000 nodes <= 0.1 s; K = 24 repeated subtasks on 200 nodes
  <= 10 s (ratio to exhaustive search);
- loops: E(start) on 1,000,000 nodes with retry loops at ~10 % of the nodes and restarts to the start
  at another ~10 %, >= 10x faster than Storm's fastest agreeing build + solve of the same chain;
  the VAP+ ladder on 10,000 nodes / K = 100 with restarts <= 2x the acyclic ladder's time;
- several modes: the generalised ladder on 10,000 nodes / K = 100 with three modes (manual,
  assisted, autonomous at every assignable node) within 2x the two-mode ladder on the same graph
  without the assisted modes, same run.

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
    return _median_cpu(fn, repeats)[0]


def _median_cpu(fn, repeats: int = 5) -> tuple[float, float]:
    """Median wall and median CPU seconds (this process, all threads) of ``repeats`` calls."""
    ts, cs = [], []
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        fn()
        ts.append(time.perf_counter() - t)
        cs.append(time.process_time() - c)
    return statistics.median(ts), statistics.median(cs)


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
            if ct.out_p[o] > 0:
                probs[int(ct.out_to[o])] = probs.get(int(ct.out_to[o]), 0.0) + float(ct.out_p[o])
        rest = 1.0 - sum(probs.values())
        if rest > 0:
            probs[fail] = rest
        lines.append(f"state {i} [{reward!r}]{label}")
        lines.append("\taction 0")
        lines += [f"\t\t{t} : {p!r}" for t, p in probs.items()]
    lines += [f"state {fail} [0] done", "\taction 0", f"\t\t{fail} : 1"]
    return "\n".join(lines) + "\n"


def numpy_pass(ct, E: np.ndarray) -> np.ndarray:
    """One vectorised NumPy pass over the arrays an evaluation reads: every outcome's ``p * E(to)``
    summed per group, plus the group constants and the mode costs (the floor a sweep is measured
    against; not an evaluation, which must go in order)."""
    v = ct.out_p * E[ct.out_to]
    g = np.add.reduceat(v, ct.group_o0[:-1]) + ct.group_const
    return ct.mode_cost + g[ct.mode_g0[:-1]]


#: Storm's solver settings tried for the E rows: (name, linear equation solver, precision or None
#: for Storm's default). The row reports the fastest that agrees with ours to 1e-9 (relative).
STORM_SETTINGS = (("default (gmm++)", None, None), ("topological", "TOPOLOGICAL", None),
                  ("acyclic", "ACYCLIC", None), ("native 1e-12", "NATIVE", "1e-12"),
                  ("topological 1e-12", "TOPOLOGICAL", "1e-12"))


def storm_fastest(ct, value: float, *, acyclic: bool) -> tuple[float, str, list[str]]:
    """Storm's build (DRN) + solve of the all-manual plan under each of :data:`STORM_SETTINGS`
    (median of 2): ``(seconds, setting, notes)`` of the fastest that agrees with ``value`` to 1e-9;
    ``(nan, "none", notes)`` when none does."""
    import stormpy
    from stormpy.environments import Environment, EquationSolverType

    notes = []
    best = (float("nan"), "none")
    with tempfile.TemporaryDirectory() as tmp:
        drn = pathlib.Path(tmp) / "m.drn"
        drn.write_text(_drn(ct))
        prop = stormpy.parse_properties('R{"cost"}=? [ F "done" ]')
        for name, solver, precision in STORM_SETTINGS:
            if solver == "ACYCLIC" and not acyclic:
                continue
            env = Environment()
            if solver is not None:
                env.solver().set_linear_equation_solver_type(getattr(EquationSolverType, solver))
            if precision is not None:
                env.solver().native().precision = stormpy.Rational(precision)
                env.solver().min_max().precision = stormpy.Rational(precision)

            def storm(env=env):
                model = stormpy.build_model_from_drn(str(drn))
                res = stormpy.model_checking(model, prop[0], environment=env)
                return res.get_value(model.initial_states[0])

            ts = []
            try:
                for _ in range(2):
                    t0 = time.perf_counter()
                    got = storm()
                    ts.append(time.perf_counter() - t0)
            except RuntimeError as exc:  # a solver that refuses the model (e.g. acyclic: goal self-loops)
                notes.append(f"{name} refused ({str(exc).splitlines()[0][:60]})")
                continue
            t = statistics.median(ts)
            rel = abs(got - value) / max(1.0, abs(value))
            notes.append(f"{name} {t:.3g} s (rel {rel:.1g})")
            if rel <= 1e-9 and not t >= best[0]:
                best = (t, name)
    return best[0], best[1], notes


def _e_rows(label: str, ct, *, acyclic: bool, repeats: int) -> list[dict]:
    """E-only, E and P fused, a NumPy pass, and Storm's fastest agreeing setting on one graph."""
    from vaplan.engine import evaluate_costs, evaluate_plan

    plan = np.zeros(len(ct.switchable), np.int8)
    E, P = evaluate_plan(ct, plan)  # warm the compiled kernels
    evaluate_costs(ct, plan)
    e_only = _median(lambda: evaluate_costs(ct, plan), repeats)
    fused = _median(lambda: evaluate_plan(ct, plan), repeats)
    finite = np.where(np.isfinite(E), E, 0.0)
    floor = _median(lambda: numpy_pass(ct, finite), repeats)
    rows = [_row(f"E(start) only, {label}", e_only, "<= 5x a NumPy pass" if acyclic else ">= 10x Storm's fastest",
                 "NumPy pass over the same arrays", e_only / floor, f"NumPy pass {floor:.3g} s; E = {E[ct.start]:.10g}"),
            _row(f"E and P(goal) fused, {label}", fused, "<= 1.3x E only", "E only", fused / e_only,
                 f"P(goal) = {P[ct.start]:.3g}")]
    try:
        import stormpy  # noqa: F401
    except ImportError:  # pragma: no cover
        return rows
    storm_s, setting, notes = storm_fastest(ct, float(E[ct.start]), acyclic=acyclic)
    rows.append(_row(f"Storm build (DRN) + solve, {label}, fastest setting agreeing to 1e-9", storm_s,
                     ">= 50x our E only" if acyclic else ">= 10x our E only", "our E only", storm_s / e_only,
                     f"fastest: {setting}; " + "; ".join(notes)))
    return rows


def bench_engine_and_load() -> list[dict]:
    import vaplan
    from vaplan.engine import compile_task

    path = _big_graph()
    size = path.stat().st_size
    out = subprocess.run([sys.executable, "-c", _LOAD_CHILD, str(path)], capture_output=True, text=True, check=True)
    load_s, rss = (float(x) for x in out.stdout.split())
    rows = [_row(f"load JSON {BIG:,} nodes ({size / 1e6:.0f} MB)", load_s, "<= 5 s, <= 4 GB", None, None,
                 f"peak RSS {rss / 2**30:.2f} GB (child process, one run)")]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        task = vaplan.load_task(path)
    ct = compile_task(task)
    return rows + _e_rows(f"{ct.n_nodes:,} nodes acyclic, {len(ct.out_to):,} outcomes", ct, acyclic=True, repeats=7)


def bench_ladder() -> list[dict]:
    import vaplan
    from vaplan.testing import write_layered_json

    CACHE.mkdir(exist_ok=True)
    rows = []
    for label, kw, name in (("4 nodes each, nearby stages", {"nodes_per_subtask": 4}, "banded"),
                            ("every node labelled, random (worst case)", {}, "random"),
                            ("every node labelled, random, 2 groups per mode", {"groups": 2}, "random_groups")):
        path = CACHE / f"ladder_{name}.json"
        if not path.exists():
            write_layered_json(path, n_nodes=10_000, width=100, n_subtasks=100, seed=2, **kw)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            task = vaplan.load_task(path)
        vaplan.levels(task)
        vaplan.levels(task, method="naive")
        inc, inc_cpu = _median_cpu(lambda t=task: vaplan.levels(t), 5)
        naive, naive_cpu = _median_cpu(lambda t=task: vaplan.levels(t, method="naive"), 3)
        a, b = vaplan.levels(task), vaplan.levels(task, method="naive")
        same = [lv.switched for lv in a.levels] == [lv.switched for lv in b.levels]
        rows.append(_row(f"VAP+ ladder, 10k nodes, K=100 ({label})", inc, "<= 0.5 s", "naive Alg. 3.1",
                         naive / inc, f"{inc_cpu:.3g} CPU s; naive {naive:.3g} s ({naive_cpu:.3g} CPU s); same "
                                      f"ladder: {same}; load average {os.getloadavg()[0]:.1f}"))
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


def loop_chain(n_nodes: int, *, width: int = 1000, seed: int = 5, retry: float = 0.1, restart: float = 0.1):
    """A layered chain with loops as compiled arrays (all-manual plan, one group per node): each node
    leads to ~2.25 random nodes of the next layer (success 0.5-0.99); its failure aborts (cost 30),
    or, at ``retry`` of the nodes, retries (itself or a node of the previous layer, cost 5), or, at
    ``restart`` of them, restarts at the start (cost 5). Evaluation order: goal 0, last layer first."""
    from vaplan.engine import CompiledTask

    rng = np.random.default_rng(seed)
    n_layers = max(2, (n_nodes - 2) // width)
    n_real = n_layers * width
    n = n_real + 2
    start = n - 1
    layer = np.repeat(np.arange(n_layers), width)  # node d = layer * width + j, d in start-to-goal order
    j = np.tile(np.arange(width), n_layers)
    index = 1 + (n_layers - 1 - layer) * width + j  # evaluation index
    k = np.maximum(1, rng.poisson(1.25, size=n_real) + 1)
    raw = rng.uniform(0.05, 1.0, size=int(k.sum()))
    owner = np.repeat(np.arange(n_real), k)
    scale = rng.uniform(0.5, 0.99, size=n_real)
    p = raw / np.bincount(owner, weights=raw)[owner] * scale[owner]
    nxt = rng.integers(0, width, size=len(raw))
    to = np.where(layer[owner] == n_layers - 1, 0, 1 + (n_layers - 2 - layer[owner]) * width + nxt)
    fail = np.clip(1.0 - np.bincount(owner, weights=p, minlength=n_real), 0.0, None)
    kind = rng.random(n_real)
    back = np.where((rng.random(n_real) < 0.5) | (layer == 0), index,
                    1 + (n_layers - layer) * width + rng.integers(0, width, size=n_real))
    dest = np.where(kind < retry, back, np.where(kind < retry + restart, start, -1))
    costs = np.round(rng.uniform(0, 20, size=n_real), 3)
    # groups in evaluation order (group id = evaluation index - 1 for real nodes, then the start)
    order = np.argsort(index)
    n_out = k + (dest >= 0)
    cnt = np.zeros(n - 1, np.int64)
    cnt[index[order] - 1] = n_out[order]
    cnt[start - 1] = width
    group_o0 = np.zeros(n, np.int64)
    np.cumsum(cnt, out=group_o0[1:])
    out_to = np.empty(group_o0[-1], np.int64)
    out_p = np.empty(group_o0[-1])
    base = group_o0[index - 1]
    first = np.repeat(base, k) + (np.arange(len(raw)) - np.repeat(np.cumsum(k) - k, k))
    out_to[first], out_p[first] = to, p
    fo = np.where(dest >= 0, base + k, -1)
    has = dest >= 0
    out_to[fo[has]], out_p[fo[has]] = dest[has], fail[has]
    s0 = group_o0[start - 1]
    out_to[s0:s0 + width] = 1 + (n_layers - 1) * width + np.arange(width)
    out_p[s0:s0 + width] = 1.0 / width
    fail_out = np.full(n - 1, -1, np.int64)
    fail_out[index - 1] = fo
    const = np.zeros(n - 1)
    const[index - 1] = np.where(has, 5.0, 30.0) * fail
    mode_cost = np.zeros(n - 1)
    mode_cost[index - 1] = costs
    mode = np.concatenate([[-1], np.arange(n - 1)]).astype(np.int64)
    return CompiledTask(ids=tuple(map(str, range(n))), index={}, start=start, switchable=(), mode_auto=mode,
                        mode_man=mode, switch=np.full(n, -1, np.int64), mode_cost=mode_cost,
                        mode_g0=np.arange(n, dtype=np.int64), group_const=const, group_o0=group_o0, out_to=out_to,
                        out_p=out_p, fail_out=fail_out, cyclic=True)


def bench_loops() -> list[dict]:
    ct = loop_chain(BIG)
    n_loops = int((ct.fail_out >= 0).sum())
    rows = _e_rows(f"{ct.n_nodes:,} nodes with loops ({n_loops:,} retry/restart failures)", ct, acyclic=False,
                   repeats=5)
    return rows + bench_ladder_restarts()


def bench_ladder_restarts() -> list[dict]:
    """The ladder with restarts against the acyclic ladder on the same graph (alternating, median of 5)."""
    import vaplan
    from vaplan.testing import random_layered_dict

    doc = random_layered_dict(7, n_nodes=10_000, width=100, n_subtasks=100)
    flat = vaplan.parse_task(doc, warn=False)
    rng = np.random.default_rng(8)
    for node in doc["nodes"].values():
        for key in ("autonomous", "manual"):
            if key in node and rng.random() < 0.2:
                node[key]["failure_to"] = "S"
                node[key]["failure_cost"] = 5.0
    loops = vaplan.parse_task(doc, warn=False)
    vaplan.levels(flat)
    vaplan.levels(loops)
    got: dict[str, list[tuple[float, float]]] = {"flat": [], "loops": []}
    for _ in range(5):  # alternating: the machine's load falls on both alike
        got["flat"].append(_median_cpu(lambda: vaplan.levels(flat), 1))
        got["loops"].append(_median_cpu(lambda: vaplan.levels(loops), 1))
    (t_flat, c_flat), (t_loops, c_loops) = ((statistics.median(w for w, _ in got[k]), statistics.median(c for _, c in got[k]))
                                            for k in ("flat", "loops"))
    return [_row("VAP+ ladder, 10k nodes, K=100, restarts at 20 % of modes", t_loops, "<= 2x the acyclic ladder",
                 "same graph without restarts", t_loops / t_flat,
                 f"acyclic {t_flat:.3g} s; CPU {c_loops:.3g} s vs {c_flat:.3g} s ({c_loops / c_flat:.2f}x); "
                 f"load average {os.getloadavg()[0]:.1f}")]


def three_modes_dict(doc: dict, seed: int = 9) -> dict:
    """``doc`` (a two-mode layered task) with an ``assisted`` mode (degree 0.5) at every assignable
    node: the manual module's outcomes at a cost between the two modules'."""
    import copy

    rng = np.random.default_rng(seed)
    out = copy.deepcopy(doc)
    out["modes"] = {"manual": 0, "assisted": 0.5, "autonomous": 1}
    for node in out["nodes"].values():
        if "subtask" in node:
            a, m = node["autonomous"], node["manual"]
            node["assisted"] = {"cost": round((a["cost"] + m["cost"]) / 2 * float(rng.uniform(0.8, 1.2)), 3),
                                "next": [dict(o) for o in m["next"]], "failure_cost": 30.0}
    return out


def bench_modes() -> list[dict]:
    """The generalised ladder (three modes) against the two-mode ladder on the same graph: the runs
    alternate (so a change of the machine's load falls on both), the ratio is of CPU seconds (what the
    load changes least), the wall times are in the note."""
    import vaplan
    from vaplan.testing import random_layered_dict

    doc = random_layered_dict(7, n_nodes=10_000, width=100, n_subtasks=100)
    two = vaplan.parse_task(doc, warn=False)
    three = vaplan.parse_task(three_modes_dict(doc), warn=False)
    a, b = vaplan.levels(two), vaplan.levels(three)  # warm: compiled kernels loaded, layouts cached
    walls: dict[str, list[float]] = {"two": [], "three": []}
    cpus: dict[str, list[float]] = {"two": [], "three": []}
    for _ in range(5):
        for name, task in (("two", two), ("three", three)):
            w, c = _median_cpu(lambda task=task: vaplan.levels(task), 1)
            walls[name].append(w)
            cpus[name].append(c)
    w2, w3 = statistics.median(walls["two"]), statistics.median(walls["three"])
    c2, c3 = statistics.median(cpus["two"]), statistics.median(cpus["three"])
    return [_row("generalised ladder, 10k nodes, K=100, 3 modes", w3, "<= 2x the two-mode ladder",
                 "two-mode ladder, same graph (CPU seconds)", c3 / c2,
                 f"3 modes {c3:.3g} CPU s ({w3:.3g} s wall), {len(b.levels)} levels; two-mode {c2:.3g} CPU s "
                 f"({w2:.3g} s wall), {len(a.levels)} levels; wall ratio {w3 / w2:.2f}; "
                 f"load average {os.getloadavg()[0]:.1f}")]


def run() -> list[dict]:
    return bench_ladder() + bench_optimum() + bench_engine_and_load() + bench_loops() + bench_modes()


if __name__ == "__main__":
    for r in run():
        print(json.dumps(r))
