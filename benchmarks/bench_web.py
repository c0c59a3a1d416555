"""Console benchmark: what-if re-plan round trip in a real browser.

A 1,002-node task (``vaplan.testing.random_layered_dict``, 10 layers of 100, every node its own
subtask, then all but 30 nodes turned into fixed steps so the level table stays readable: 30
switchable subtasks, 31 levels). In chromium, a probability slider is moved and the time from the
``input`` event to the re-rendered level table (layout included) is measured by the page itself
(``performance.now()``). Baseline: the same change planned from scratch in the server process
(``task.with_values`` + ``vaplan.levels`` + ``vaplan.optimum``), i.e. without the online planner,
browser or network.
"""

from __future__ import annotations

import os
import shutil
import statistics
import tempfile
import time

import numpy as np

import vaplan

ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
TARGET_S = 0.100
MOVES = 40


def bench_task(n_nodes: int = 1100, k: int = 30, seed: int = 1):
    from vaplan.testing import random_layered_dict

    d = random_layered_dict(seed, n_nodes=n_nodes, width=100, n_subtasks=k, repeat=False)
    ids = [n for n in d["nodes"] if n not in ("S", "goal")]
    keep = set(np.random.default_rng(seed).choice(len(ids), k, replace=False).tolist())
    subs = {}
    for i, nid in enumerate(ids):
        node = d["nodes"][nid]
        if i in keep:
            s = f"P{len(subs) + 1}"
            subs[s] = f"subtask {s}"
            node["subtask"] = s
        else:
            d["nodes"][nid] = {"fixed": node["autonomous"]}
    d["subtasks"] = subs
    d["name"] = f"layered {len(d['nodes'])} nodes"
    return vaplan.parse_task(d, warn=False)


def _baseline(task, path, values) -> float:
    times = []
    for v in values:
        t0 = time.perf_counter()
        t = task.with_values({path: float(v)})
        vaplan.levels(t)
        vaplan.optimum(t)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def run() -> list[dict]:
    from vaplan.web import create_app, start_in_thread

    task = bench_task()
    sw = set(task.switchable)
    node = next(n for n in task.topological_order if task.nodes[n].subtask in sw)
    path = f"nodes.{node}.autonomous.next[0].p"
    p0 = float(task.get(path))
    values = [round(max(0.001, p0 * (0.2 + 0.8 * (i % 20) / 19)), 3) for i in range(MOVES)]
    base = _baseline(task, path, values[:10])
    if not os.path.exists("/usr/bin/chromium"):
        return [{"benchmark": "web what-if round trip (1,002 nodes, browser)", "median_s": float("nan"),
                 "target": "<= 0.1 s", "baseline": "from-scratch re-plan in process", "ratio": None,
                 "note": "skipped: /usr/bin/chromium missing"}]
    from playwright.sync_api import sync_playwright

    app = create_app(tasks=[task])
    srv, url = start_in_thread(app)
    profile = tempfile.mkdtemp(prefix="vaplan-bench-")
    try:
        entry = next(iter(app.app.state.console.tasks.values()))
        entry.evaluate({})  # warm (numba, planner)
        with sync_playwright() as p:
            ctx = p.chromium.launch_persistent_context(profile, executable_path="/usr/bin/chromium", args=ARGS,
                                                       headless=True, viewport={"width": 1400, "height": 900})
            page = ctx.new_page()
            page.goto(url + "/#plan")
            page.wait_for_selector("body[data-live='1']", timeout=30000)
            page.wait_for_selector("#level-table td.c")
            page.fill("#param-q", path)
            page.wait_for_selector("#param-results div[data-i]")
            page.click("#param-results div[data-i]")
            sel = f".param[data-path='{path}'] input"
            page.wait_for_selector(sel)
            for v in values:
                n0 = len(page.evaluate("window.vaplan.timings()"))
                page.eval_on_selector(sel, "(el, v) => { el.value = v; el.dispatchEvent(new Event('input')); }", v)
                page.wait_for_function(f"window.vaplan.timings().length > {n0}", timeout=10000)
            ms = page.evaluate("window.vaplan.timings()")[-MOVES:]
            rows = int(page.eval_on_selector_all("#level-table td.c", "els => els.length"))
            ctx.close()
    finally:
        srv.should_exit = True
        srv.thread.join(10)
        shutil.rmtree(profile, ignore_errors=True)
    med = statistics.median(ms) / 1000.0
    return [{"benchmark": "web what-if round trip (1,002 nodes, browser)", "median_s": med, "target": "<= 0.1 s",
             "baseline": "from-scratch re-plan in process (with_values + levels + optimum)", "ratio": med / base,
             "note": f"{len(task.nodes)} nodes, {len(task.switchable)} subtasks, {rows} table cells; slider input -> "
                     f"WebSocket -> online planner -> re-rendered table; p90 {np.percentile(ms, 90):.1f} ms, "
                     f"max {max(ms):.1f} ms over {len(ms)} moves; baseline median {base * 1000:.1f} ms"}]


if __name__ == "__main__":  # pragma: no cover
    for row in run():
        print(row)
