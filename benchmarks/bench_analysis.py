"""Benchmarks of vaplan.analysis: online re-planning per update, sensitivity, Monte Carlo."""

from __future__ import annotations

import os
import time

import numpy as np


def _online(n_nodes: int, k: int, *, one: bool, updates: int = 200) -> dict:
    import dataclasses

    import vaplan
    from vaplan.analysis import OnlinePlanner
    from vaplan.testing import random_chain_task

    task = random_chain_task(n_nodes, k, seed=2, one_node_per_subtask=one)
    planner = OnlinePlanner(task)
    rng = np.random.default_rng(0)
    paths = [p for p, _ in task.parameters()]
    times = []
    for _ in range(updates):
        path = paths[rng.integers(len(paths))]
        value = planner.get(path) * 0.9
        t0 = time.perf_counter()
        planner.update({path: value})
        planner.levels()
        if one:
            planner.optimum()
        times.append(time.perf_counter() - t0)
    # baseline: full recomputation of the same result
    base = []
    for _ in range(5):
        t0 = time.perf_counter()
        t = dataclasses.replace(planner.task)  # a copy keeps no derived values: compiled afresh
        vaplan.levels(t)
        if one:
            vaplan.optimum(t)
        base.append(time.perf_counter() - t0)
    med, bmed = float(np.median(times)), float(np.median(base))
    what = "levels()+optimum()" if one else "levels() (optimum needs branch and bound: full)"
    target = "<= 1 ms" if n_nodes <= 1000 else "<= 10 ms"
    return {"benchmark": f"online update + {what}, {n_nodes} nodes, K={k}, "
                         f"{'one node' if one else 'several nodes'} per subtask",
            "median_s": med, "target": target, "baseline": "vaplan.levels/optimum from scratch",
            "ratio": bmed / med if med else None, "note": f"{updates} random single-parameter updates"}


def _sensitivity() -> dict:
    from vaplan.analysis import sensitivity
    from vaplan.testing import random_chain_task

    task = random_chain_task(200, 10, seed=1, one_node_per_subtask=True, grouped_fraction=0.2)
    sensitivity(random_chain_task(10, 3, seed=0))  # warm the compiled kernels
    t0 = time.perf_counter()
    res = sensitivity(task)
    dt = time.perf_counter() - t0
    return {"benchmark": f"sensitivity, 200 nodes, K=10, {len(res.parameters)} parameters", "median_s": dt,
            "target": "exact intervals for every parameter", "baseline": None, "ratio": None, "note": "one run"}


def _uncertainty() -> dict:
    from vaplan.analysis import uncertainty
    from vaplan.testing import annotated, random_chain_task

    task = annotated(random_chain_task(1000, 30, seed=1, one_node_per_subtask=True))
    uncertainty(task, samples=50)
    t0 = time.perf_counter()
    uncertainty(task, samples=10_000)
    dt = time.perf_counter() - t0
    return {"benchmark": "uncertainty: 10,000 posterior samples, 1,000 nodes, K=30", "median_s": dt,
            "target": "<= 10 s", "baseline": None, "ratio": None, "note": "one run (31 level plans + optimum per sample)"}


def _diagnostics() -> dict:
    from vaplan.analysis.diagnostics import diagnostics
    from vaplan.testing import random_chain_task

    task = random_chain_task(200, 20, seed=3, one_node_per_subtask=True)
    ops = {f"op{i}": random_chain_task(200, 20, seed=3, one_node_per_subtask=True, scale=1 + 0.05 * i) for i in range(10)}
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        diagnostics(task, operators=ops)
        times.append(time.perf_counter() - t0)
    return {"benchmark": "thesis diagnostics, 200 nodes, K=20, 10 operator files", "median_s": float(np.median(times)),
            "target": "interactive (< 5 s)", "baseline": None, "ratio": None, "note": "3 repeats"}


def _scale() -> float:
    """``VAPLAN_BENCH_SCALE`` (default 1) shrinks the scale-out jobs for a quick check."""
    import os

    return float(os.environ.get("VAPLAN_BENCH_SCALE", "1"))


def _big_task():
    """3,000 nodes, 20 subtasks on many nodes (repeated subtasks), fitted-looking annotations."""
    from vaplan.testing import annotated, random_chain_task

    return annotated(random_chain_task(3000, 20, seed=1))


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def _local_client(n: int):
    """This session's local cluster of ``n`` process workers (started on first use)."""
    from vaplan import parallel

    with parallel.client(local="processes", workers=n) as c:
        return c


def _cpu_timed(fn, client=None):
    """(wall seconds, CPU seconds of this process and, with ``client`` (a callable returning the
    client afterwards), of every worker process, result)."""
    from vaplan import parallel

    def workers():
        c = client() if client is not None else None
        return sum(c.run(parallel.cpu_seconds).values()) if c is not None else 0.0

    w0 = workers() if client is not None and client.__name__ != "_fresh" else 0.0
    c0 = time.process_time()
    wall, out = _timed(fn)
    cpu = time.process_time() - c0 + (workers() - w0 if client is not None else 0.0)
    return wall, cpu, out


def _batches() -> dict:
    """``uncertainty()``'s cache-sized batches (``BATCH_BYTES``) against one batch of every sample,
    on one core, alternating, CPU seconds."""
    import importlib

    import numba

    U = importlib.import_module("vaplan.analysis.uncertainty")
    task = _big_task()
    n = max(50, int(1000 * _scale()))
    default = U.BATCH_BYTES
    U.uncertainty(task, samples=20)
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    got: dict[int, list[float]] = {default: [], 1 << 40: []}
    try:
        for rep in range(5):
            for b in got:
                U.BATCH_BYTES = b
                c0 = time.process_time()
                U.uncertainty(task, samples=n, seed=rep, chunk=n)
                got[b].append(time.process_time() - c0)
    finally:
        U.BATCH_BYTES = default
        numba.set_num_threads(before)
    small, one = float(np.median(got[default])), float(np.median(got[1 << 40]))
    return {"benchmark": f"uncertainty {n} samples, 3,000 nodes, one core: batches of ~{default >> 20} MB arrays",
            "median_s": small, "target": "faster than one batch", "baseline": f"one batch of {n} samples",
            "ratio": one / small, "note": "CPU seconds, median of 5 alternating runs"}


def _malloc_job(doc: dict, n: int) -> float:
    """CPU seconds of ``n`` Monte Carlo samples of the task ``doc`` in this (worker) process."""
    from vaplan.analysis import uncertainty
    from vaplan.model import parse_task

    task = parse_task(doc, warn=False)
    uncertainty(task, samples=20)
    c0 = time.process_time()
    uncertainty(task, samples=n, seed=1)
    return time.process_time() - c0


def _malloc() -> dict:
    """The same Monte Carlo job in a worker of a plain ``distributed.LocalCluster`` (Dask's nanny
    sets ``MALLOC_TRIM_THRESHOLD_``; no vaplan plugin, so ``restore_malloc`` never runs) and in a
    worker of vaplan's local cluster."""
    import dask
    import distributed

    from vaplan import parallel
    from vaplan.model import task_to_dict

    doc = task_to_dict(_big_task())
    n = max(50, int(1000 * _scale()))
    parallel.shutdown()
    lean = {k: v for k, v in parallel.LEAN.items() if k != "distributed.nanny.pre-spawn-environ"}
    with dask.config.set(lean), distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                                          host="127.0.0.1", dashboard_address=None) as cl, \
            distributed.Client(cl, set_as_default=False) as c:
        trimmed = [c.submit(_malloc_job, doc, n, pure=False).result() for _ in range(3)]
    c = _local_client(1)
    plain = [c.submit(_malloc_job, doc, n, pure=False).result() for _ in range(3)]
    parallel.shutdown()
    t, p_ = float(np.median(trimmed)), float(np.median(plain))
    return {"benchmark": f"Monte Carlo {n} samples in a Dask worker: vaplan's local cluster", "median_s": p_,
            "target": "faster than Dask's MALLOC_TRIM_THRESHOLD_ worker", "baseline": "Dask's default nanny environment",
            "ratio": t / p_, "note": "worker CPU seconds, median of 3; the baseline worker is not warmed, so "
                                     "restore_malloc never runs in it"}


def _sweep() -> list[dict]:
    """``sweep --samples`` side by side: sequential (one core), threads x2, local processes x2
    (start-up included, then again on the started cluster), a real ``dask scheduler`` + 2
    ``dask worker`` processes on loopback; the in-process ``uncertainty()`` call (numba's threads on
    every core) for reference; Dask overhead per job; per-worker start-up; sensitivity over many
    parameters."""
    import os

    from vaplan import parallel
    from vaplan.analysis import sweep, uncertainty
    from vaplan.testing import random_chain_task

    load = os.getloadavg()[0]
    task = _big_task()
    samples = max(40, int(16_000 * _scale()))
    chunk = 250
    run = {"samples": samples, "chunk": chunk, "seed": 0, "keep_samples": False}
    sweep.monte_carlo(task, samples=50, chunk=50)  # this process's kernels warm, as in a long session
    seq, seq_cpu, ref = _cpu_timed(lambda: sweep.monte_carlo(task, local="sync", **run))
    inproc, _, _ = _cpu_timed(lambda: uncertainty(task, samples=samples, chunk=chunk))
    thr, thr_cpu, r_thr = _cpu_timed(lambda: sweep.monte_carlo(task, local="threads", workers=2, **run))
    parallel.shutdown()

    def _fresh():
        return _local_client(2)

    proc, proc_cpu, r_proc = _cpu_timed(lambda: sweep.monte_carlo(task, local="processes", workers=2, **run),
                                        _fresh)
    warm, warm_cpu, r_warm = _cpu_timed(lambda: sweep.monte_carlo(task, local="processes", workers=2, **run),
                                        lambda: _local_client(2))  # this run's CPU only
    parallel.shutdown()
    with parallel.LoopbackCluster(2) as lb:
        loop, loop_cpu, r_loop = _cpu_timed(lambda: sweep.monte_carlo(task, scheduler=lb.address, **run),
                                            lambda: lb.client)
    same = all(r.to_dict() == ref.to_dict() for r in (r_thr, r_proc, r_warm, r_loop))
    what = f"sweep --samples {samples} --chunk {chunk}, 3,000 nodes, K=20 (repeated subtasks)"
    note = f"sequential {seq:.1f} s ({seq / samples * 1e3:.2f} ms/sample on one core, {seq_cpu:.1f} CPU s); " \
           f"in-process uncertainty() on numba's threads {inproc:.1f} s; identical results: {same}; " \
           f"load average {load:.1f} at start"
    rows = [
        {"benchmark": f"{what}: 2 local process workers, cluster start-up included", "median_s": proc,
         "target": ">= 1.8x sequential", "baseline": "local=sync", "ratio": seq / proc,
         "note": note + f"; {proc_cpu:.1f} CPU s in all processes; {inproc / proc:.2f}x the in-process call"},
        {"benchmark": f"{what}: 2 local process workers, cluster started (the task built on the workers)",
         "median_s": warm, "target": ">= 1.8x sequential", "baseline": "local=sync", "ratio": seq / warm,
         "note": f"{warm_cpu:.1f} CPU s in all processes; {inproc / warm:.2f}x the in-process call"},
        {"benchmark": f"{what}: dask scheduler + 2 dask worker processes on loopback", "median_s": loop,
         "target": ">= 1.7x sequential", "baseline": "local=sync", "ratio": seq / loop,
         "note": f"workers started before; {loop_cpu:.1f} CPU s in client + workers; "
                 f"{inproc / loop:.2f}x the in-process call"},
        {"benchmark": f"{what}: threads x2", "median_s": thr, "target": "never slower than sequential",
         "baseline": "local=sync", "ratio": seq / thr,
         "note": f"sampling is Python (GIL), kernels nogil; {thr_cpu:.1f} CPU s"},
    ]
    # Dask overhead per job and per-worker start-up (compiled cache present)
    with parallel.client(local="processes", workers=2) as c:
        n = 200
        t0 = time.perf_counter()
        parallel.run_jobs(abs, list(range(n)), local="processes", workers=2)
        per_job = (time.perf_counter() - t0) / n * c.nthreads().__len__()
    rows.append({"benchmark": "Dask overhead per job (2 local processes, 200 no-op jobs)", "median_s": per_job,
                 "target": "< 5 % of a chunk", "baseline": None, "ratio": None,
                 "note": f"one {chunk}-sample chunk ~ {seq / samples * chunk:.2f} s: "
                         f"{100 * per_job / (seq / samples * chunk):.2f} % overhead"})
    parallel.shutdown()
    stask = random_chain_task(200, 10, seed=1, one_node_per_subtask=True, grouped_fraction=0.2)
    s_seq, a = _timed(lambda: sweep.sensitivity_sweep(stask, chunk=64, local="sync"))
    s_par, b = _timed(lambda: sweep.sensitivity_sweep(stask, chunk=64, local="processes", workers=2))
    parallel.shutdown()
    rows.append({"benchmark": f"sensitivity of {len(a.parameters)} parameters, 200 nodes: 2 local processes",
                 "median_s": s_par, "target": "faster than sequential", "baseline": "local=sync",
                 "ratio": s_seq / s_par, "note": f"identical: {a == b}; start-up included"})
    return rows


_PER_CORE_CHILD = """
import json, sys, time, warnings


def main():
    warnings.simplefilter("ignore")
    import vaplan
    from vaplan import parallel
    from vaplan.analysis import sweep, uncertainty

    mode, path, samples, chunk = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
    task = vaplan.load_task(path)
    run = dict(samples=samples, chunk=chunk, seed=0, keep_samples=False)
    if mode == "started":  # the cluster up and warm before the sweep (as in a long session)
        with parallel.client(local="processes", workers=2):
            pass
    t0 = time.perf_counter()
    if mode == "inprocess":
        uncertainty(task, samples=samples, chunk=chunk, seed=0)
        summary = None
    elif mode == "here":  # the jobs in this process, numba's threads (the CLI without Dask options)
        summary = sweep.monte_carlo(task, local=None, **run).to_dict()
    else:
        local = "sync" if mode == "one-core" else "processes"
        start = "auto" if mode == "auto" else "now"
        summary = sweep.monte_carlo(task, local=local, workers=2, start=start, **run).to_dict()
    from vaplan.parallel import _cluster

    print(json.dumps({"seconds": time.perf_counter() - t0, "summary": summary,
                      "started": ("processes", 2) in _cluster._CLUSTERS}))


if __name__ == "__main__":
    main()
"""


#: the larger sweep of :func:`_per_core`'s start='auto' pair (where the workers pay off)
PER_CORE_BIG = 16_000


def _per_core() -> list[dict]:
    """Per-core scaling of a 2,000-sample sweep of the 3,000-node task with 20 repeated subtasks: the
    same script in fresh processes, on one core (``taskset -c 0``, one numba thread, ``local=sync``)
    against two local process workers on both cores (cluster start-up included, and on a cluster
    started before), and the in-process ``uncertainty()`` call on both cores (numba's threads);
    then the user's commands end to end (``vaplan sweep`` with and without ``--local processes
    --workers 2``: Python, the task's load and the workers' start-up counted), and ``start="auto"``
    (what the CLI runs) beside the jobs in this process at 2,000 and at 16,000 samples; alternating,
    median of 3 (the 16,000-sample pair once). Timed from the loaded task to the summary unless
    said."""
    import json
    import os
    import pathlib
    import shutil
    import statistics
    import subprocess
    import sys
    import tempfile
    import time as _time

    from vaplan.model import write_task

    path = pathlib.Path(__file__).resolve().parent.parent / "bench-results" / "per_core_3000.json"
    path.parent.mkdir(exist_ok=True)
    if not path.exists():
        write_task(_big_task(), path)
    samples, chunk = max(250, int(2000 * _scale())), 250
    big = max(1000, int(PER_CORE_BIG * _scale()))
    cli = [sys.executable, "-m", "vaplan", "sweep", str(path), "--samples", str(samples), "--chunk", str(chunk),
           "--json"]
    with tempfile.TemporaryDirectory() as tmp:
        child = pathlib.Path(tmp) / "per_core_child.py"
        child.write_text(_PER_CORE_CHILD)
        taskset = shutil.which("taskset")

        def run(mode: str, n: int = samples) -> dict:
            env = dict(os.environ)
            if mode.startswith("cli"):
                cmd = cli + (["--local", "processes", "--workers", "2"] if mode == "cli-processes" else [])
                t0 = _time.perf_counter()
                out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True, timeout=1800)
                return {"seconds": _time.perf_counter() - t0, "summary": json.loads(out.stdout)["monte_carlo"][str(path)]}
            cmd = [sys.executable, str(child), mode, str(path), str(n), str(chunk)]
            if mode == "one-core":
                env["NUMBA_NUM_THREADS"] = "1"
                if taskset:
                    cmd = [taskset, "-c", "0", *cmd]
            out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True, timeout=1800)
            return json.loads(out.stdout.strip().splitlines()[-1])

        modes = ("one-core", "fresh", "started", "inprocess", "here", "auto", "cli", "cli-processes")
        got: dict[str, list[dict]] = {m: [] for m in modes}
        load = os.getloadavg()[0]
        for _ in range(3):
            for m in modes:
                got[m].append(run(m))
        big_here, big_auto = run("here", big), run("auto", big)
        load_end = os.getloadavg()[0]
    med = {m: statistics.median(r["seconds"] for r in got[m]) for m in modes}
    ref = got["one-core"][0]["summary"]
    same = all(r["summary"] == ref for m in modes if m != "inprocess" for r in got[m])
    started = sum(r["started"] for r in got["auto"])
    what = f"per-core scaling, sweep --samples {samples} --chunk {chunk}, 3,000 nodes, K=20 (repeated)"
    note = (f"one core {med['one-core']:.2f} s (taskset -c 0{'' if taskset else ' unavailable'}, 1 numba "
            f"thread), in-process uncertainty() on both cores {med['inprocess']:.2f} s; identical summaries: "
            f"{same}; median of 3 alternating fresh processes; load average {load:.1f} at start, "
            f"{load_end:.1f} at the end")
    return [
        {"benchmark": f"{what}: 2 process workers, cluster started before", "median_s": med["started"],
         "target": ">= 1.7x one core", "baseline": "one core (taskset)", "ratio": med["one-core"] / med["started"],
         "note": note + f"; {med['inprocess'] / med['started']:.2f}x the in-process run on both cores"},
        {"benchmark": f"{what}: 2 process workers started at once (start='now'), start-up counted",
         "median_s": med["fresh"], "target": "(for reference)", "baseline": "in-process uncertainty()",
         "ratio": med["inprocess"] / med["fresh"], "note": f"{med['one-core'] / med['fresh']:.2f}x one core"},
        {"benchmark": f"{what}: start='auto' (what --local processes runs), start-up counted",
         "median_s": med["auto"], "target": "never slower than the sequential run on both cores",
         "baseline": "the jobs in this process (no Dask options)", "ratio": med["here"] / med["auto"],
         "note": f"workers started in {started} of 3 runs; in this process {med['here']:.2f} s, "
                 f"{med['inprocess'] / med['auto']:.2f}x the in-process uncertainty()"},
        {"benchmark": f"{what}: the user's command `vaplan sweep ... --local processes --workers 2`, end to end",
         "median_s": med["cli-processes"], "target": "never slower than the sequential run on both cores",
         "baseline": "`vaplan sweep ...` without Dask options", "ratio": med["cli"] / med["cli-processes"],
         "note": "wall time of the whole command: Python, imports, the task's load, start-up, exit"},
        {"benchmark": f"sweep --samples {big} --chunk {chunk}, 3,000 nodes, K=20: start='auto', start-up counted",
         "median_s": big_auto["seconds"], "target": "faster than the jobs in this process once workers pay off",
         "baseline": "the jobs in this process (no Dask options)", "ratio": big_here["seconds"] / big_auto["seconds"],
         "note": f"workers started: {big_auto['started']}; identical summaries: "
                 f"{big_auto['summary'] == big_here['summary']}; one run each"},
    ]


def _worker_start() -> dict:
    """A fresh one-process local cluster to its first result (spawn, imports, warm-ups, first job),
    median of 3."""
    import statistics

    from vaplan import parallel

    times = []
    for _ in range(3):
        parallel.shutdown()
        t0 = time.perf_counter()
        parallel.run_jobs(abs, [-1, -2], local="processes", workers=1)
        times.append(time.perf_counter() - t0)
    parallel.shutdown()
    return {"benchmark": "per-worker start-up to first result (compiled cache present)",
            "median_s": statistics.median(times), "target": "<= 2 s (it was 2.25 s)", "baseline": None,
            "ratio": None, "note": f"a fresh 1-process LocalCluster: spawn, imports, the registered warm-ups "
                                   f"({len(parallel.registered())}), first job; median of 3, "
                                   f"{min(times):.2f}-{max(times):.2f} s"}


def _simulate() -> dict:
    import os

    import vaplan
    from vaplan import parallel
    from vaplan.sim import PolicySpec, simulate

    task = vaplan.load_task(__import__("pathlib").Path(vaplan.__file__).parent / "examples" / "disinfection.yaml")
    trials = max(2000, int(1_000_000 * _scale()))
    load = os.getloadavg()[0]
    one, one_cpu, a = _cpu_timed(lambda: simulate(task, PolicySpec("optimal"), trials=trials, seed=1, workers=1))
    parallel.shutdown()

    def _fresh():
        return _local_client(2)

    two, two_cpu, b = _cpu_timed(lambda: simulate(task, PolicySpec("optimal"), trials=trials, seed=1, workers=2),
                                 _fresh)
    parallel.shutdown()
    return {"benchmark": f"simulate {trials:,} trials (disinfection, optimal level): 2 workers", "median_s": two,
            "target": ">= 1.8x one worker", "baseline": "workers=1", "ratio": one / two,
            "note": f"one worker {one:.1f} s ({one_cpu:.1f} CPU s), two {two_cpu:.1f} CPU s in all processes; "
                    f"identical costs: {a.costs == b.costs}; start-up included; load average {load:.1f}"}


def _predictor() -> dict:
    import random

    from vaplan.analysis.predict import Predictor
    from vaplan.data import Event
    from vaplan.model import loads_task

    task = loads_task("""
format: vaplan/1
name: b
start: b
subtasks: {PB: b}
nodes:
  b: {subtask: PB, autonomous: {cost: 1, next: [{to: G, p: 0.8}], failure_cost: 4},
                   manual: {cost: 3, next: [{to: G, p: 0.95}], failure_cost: 4}}
  G: {goal: true}
""")
    import tempfile

    from vaplan.data import open_store

    rng = random.Random(0)
    events = []
    for k in range(5000):
        x = rng.uniform(-2, 2)
        ok = rng.random() < 1 / (1 + np.exp(-2 * x))
        events.append(Event(trial_id=f"t{k}", node="b", subtask="PB", mode="autonomous", start=0, end=1,
                            result="success" if ok else "fault", next_node="G" if ok else "", features={"x": x}))
    store = open_store(tempfile.mkdtemp(prefix="vaplan-bench-") + "/t.db")
    store.add_events(events, task=task)
    table = store.events()
    store.close()
    t0 = time.perf_counter()
    pred = Predictor.fit(table, task)
    fit_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for i in range(200):
        pred.updates({"x": (i % 40) / 10 - 2})
    upd = (time.perf_counter() - t0) / 200
    cal = pred.calibration["nodes.b.autonomous"]
    return {"benchmark": "predictor: P(success) per fresh reading (logistic regression)", "median_s": upd,
            "target": "<= 5 ms per reading", "baseline": None, "ratio": None,
            "note": f"fit on 5,000 executions {fit_s:.2f} s; held-out Brier {cal.brier:.3f} vs base rate "
                    f"{cal.brier_baseline:.3f}"}


def _online_restarts(n_nodes: int = 1000, k: int = 30, updates: int = 60) -> dict:
    """OnlinePlanner update + levels on a graph whose failures restart at the start (1 % of the groups)."""
    import dataclasses
    from types import MappingProxyType

    from vaplan.analysis import OnlinePlanner
    from vaplan.testing import random_chain_task

    task = random_chain_task(n_nodes, k, seed=2, one_node_per_subtask=True)
    rng = np.random.default_rng(1)
    nodes = {}
    for nid, node in task.nodes.items():
        modes = {name: dataclasses.replace(m, groups=tuple(
            dataclasses.replace(g, failure_to=task.start) if rng.random() < 0.01 else g for g in m.groups))
            for name, m in node.modes.items()}
        nodes[nid] = dataclasses.replace(node, modes=MappingProxyType(modes))
    task = dataclasses.replace(task, nodes=MappingProxyType(nodes))
    planner = OnlinePlanner(task)
    paths = [p for p, _ in task.parameters()]
    times = []
    for _ in range(updates):
        path = paths[rng.integers(len(paths))]
        value = planner.get(path) * 0.9
        t0 = time.perf_counter()
        planner.update({path: value})
        planner.levels()
        times.append(time.perf_counter() - t0)
    return {"benchmark": f"online update + levels() with restarts, {n_nodes} nodes, K={k}",
            "median_s": float(np.median(times)), "target": "<= 1 ms", "baseline": None, "ratio": None,
            "note": f"{updates} random single-parameter updates; the ladder kept on the graph cut at the start "
                    "(per level: values, restart and reach probabilities; candidates by the "
                    "performance-difference identity, E = a / (1 - b)), recomputed at the changed node's "
                    "ancestors"}


def _with_loops(task, *, restart: float, retry: float, seed: int = 1):
    """``task`` with a share of its outcome groups failing back to the start (``restart``) or to their
    own node (``retry``)."""
    import dataclasses
    from types import MappingProxyType

    rng = np.random.default_rng(seed)

    def group(g, nid):
        r = rng.random()
        if r < restart:
            return dataclasses.replace(g, failure_to=task.start)
        if r < restart + retry:
            return dataclasses.replace(g, failure_to=nid)
        return g

    nodes = {nid: dataclasses.replace(node, modes=MappingProxyType(
        {name: dataclasses.replace(m, groups=tuple(group(g, nid) for g in m.groups)) for name, m in node.modes.items()}))
        for nid, node in task.nodes.items()}
    return dataclasses.replace(task, nodes=MappingProxyType(nodes))


def _online_levels(updates: int = 200) -> list[dict]:
    """OnlinePlanner update + levels() on the 1,000-node task, acyclic and with restarts (5 % of the
    groups) and retries (5 %), against a fresh vaplan.levels of the same task in the same run."""
    import dataclasses

    import vaplan
    from vaplan.analysis import OnlinePlanner
    from vaplan.testing import random_chain_task

    base = random_chain_task(1000, 30, seed=2, one_node_per_subtask=True)
    rows = []
    for label, task in (("acyclic", base), ("restarts 5 % + retries 5 %", _with_loops(base, restart=0.05, retry=0.05))):
        planner = OnlinePlanner(task)
        rng = np.random.default_rng(0)
        paths = [p for p, _ in task.parameters()]
        times = []
        for i in range(updates + 20):
            path = paths[rng.integers(len(paths))]
            value = planner.get(path) * 0.9
            t0 = time.perf_counter()
            planner.update({path: value})
            planner.levels()
            if i >= 20:  # the first updates load the kernels
                times.append(time.perf_counter() - t0)
        base_t = []
        for _ in range(5):
            t = dataclasses.replace(planner.task)  # compiled afresh
            t0 = time.perf_counter()
            vaplan.levels(t)
            base_t.append(time.perf_counter() - t0)
        got, want = planner.levels(), vaplan.levels(planner.task)
        same = [lv.switched for lv in got.levels] == [lv.switched for lv in want.levels]
        rel = max(abs(a.expected_cost - b.expected_cost) / max(1.0, abs(b.expected_cost))
                  for a, b in zip(got.levels, want.levels, strict=True))
        med, bmed = float(np.median(times)), float(np.median(base_t))
        rows.append({"benchmark": f"online update + levels(), 1,000 nodes, K=30, {label}", "median_s": med,
                     "target": "<= 0.5 ms", "baseline": "vaplan.levels from scratch", "ratio": bmed / med,
                     "note": f"{updates} random single-parameter updates; fresh levels {bmed * 1e3:.3g} ms; "
                             f"after the last: same ladder {same}, costs within {rel:.1g} rel; "
                             f"load {os.getloadavg()[0]:.1f}"})
    return rows


def run() -> list[dict]:
    return [
        *_online_levels(),
        _online_restarts(),
        _online(1000, 30, one=True),
        _online(1000, 30, one=False),
        _online(10_000, 30, one=True, updates=60),
        _online(10_000, 30, one=False, updates=60),
        _sensitivity(),
        _uncertainty(),
        _diagnostics(),
        _batches(),
        _malloc(),
        *_per_core(),
        _worker_start(),
        *_sweep(),
        _simulate(),
        _predictor(),
    ]


if __name__ == "__main__":
    for row in run():
        print(row)
