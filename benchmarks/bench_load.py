"""Loading big task files: JSON with and without loops, the binary ``.vaplan.npz``, YAML.

Targets on the 2-core machine, for the layered graph of 1,000,000 nodes (~4.5 outcomes per mode,
two modes per node, :func:`vaplan.testing.write_layered_json`):

- the acyclic JSON file <= 5 s;
- the same graph with loops (10 % of the modes retry, 10 % restart at the start: ``failure_to``)
  <= 10 s and <= 4 GB peak memory, like the acyclic file;
- the ``.vaplan.npz`` of the acyclic graph (``vaplan convert``) <= 2 s;
- ``vaplan check`` on the JSON file with loops (load, lint, the loop checks, the summary) within the
  load's limits, <= 10 s and <= 4 GB (its baseline: the load alone).

Each load runs in a fresh child process (``import vaplan`` done before the clock starts, the compiled
reader's first use included, as ``vaplan check FILE`` feels it) and reports its CPU seconds and peak RSS
(``VAPLAN_BENCH_REPEATS`` fresh processes a file, default 3). The baseline
of the JSON rows is the standard library's ``json.loads`` of the same bytes (a parse that checks
nothing and builds Python objects), of the npz row the JSON load of the same task, each in the same
run; the npz rows also check that the task read gives the same E(start) as the JSON file (plan: no
subtask switched). YAML (out of scope at this size) is timed at 10,000 nodes. ``VAPLAN_BENCH_NODES``
shrinks the graphs for a quick run; generated files are cached in ``bench-results/`` (gitignored).
"""

from __future__ import annotations

import json
import os
import pathlib
import statistics
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
CACHE = ROOT / "bench-results"
BIG = int(os.environ.get("VAPLAN_BENCH_NODES", "1000000"))
REPEATS = int(os.environ.get("VAPLAN_BENCH_REPEATS", "3"))

_CHILD = """
import json, resource, sys, time, warnings
warnings.simplefilter("ignore")
mode, path = sys.argv[1], sys.argv[2]
if mode == "stdlib":
    t, c = time.perf_counter(), time.process_time()
    with open(path, "rb") as fh:
        doc = json.loads(fh.read())
    dt, cpu = time.perf_counter() - t, time.process_time() - c
    value = None
else:
    import vaplan
    from vaplan.engine import expected_cost
    t, c = time.perf_counter(), time.process_time()
    task = vaplan.load_task(path)
    dt, cpu = time.perf_counter() - t, time.process_time() - c
    value = expected_cost(task, []).expected_cost if mode == "check" else None
    if mode == "cli-check":  # `vaplan check FILE` after the load (lint, loop checks, the summary)
        import contextlib, io
        from vaplan.cli import main
        with contextlib.redirect_stdout(io.StringIO()):
            main(["check", "--json", path])
        dt, cpu = time.perf_counter() - t, time.process_time() - c
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
print(json.dumps({"seconds": dt, "cpu": cpu, "rss": rss, "value": value}))
"""


def _child(mode: str, path: pathlib.Path) -> dict:
    out = subprocess.run([sys.executable, "-c", _CHILD, mode, str(path)], capture_output=True, text=True, check=True,
                         timeout=3600)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _timed(mode: str, path: pathlib.Path, repeats: int) -> tuple[float, float, list[float], float]:
    """Median seconds and the largest peak RSS of ``repeats`` fresh child loads, all the times, and
    the median CPU seconds (user + system: what the machine's load changes least)."""
    got = [_child(mode, path) for _ in range(repeats)]
    ts = [g["seconds"] for g in got]
    return statistics.median(ts), max(g["rss"] for g in got), ts, statistics.median(g["cpu"] for g in got)


def _files() -> dict[str, pathlib.Path]:
    from vaplan.testing import write_layered_json

    CACHE.mkdir(exist_ok=True)
    files = {"acyclic": CACHE / f"layered_{BIG}.json", "loops": CACHE / f"layered_loops_{BIG}.json"}
    if not files["acyclic"].exists():
        write_layered_json(files["acyclic"], n_nodes=BIG, width=1000, n_subtasks=100, seed=1)
    if not files["loops"].exists():
        write_layered_json(files["loops"], n_nodes=BIG, width=1000, n_subtasks=100, seed=1, retry=0.1, restart=0.1)
    for name in ("acyclic", "loops"):
        npz = CACHE / f"{files[name].stem}.vaplan.npz"
        if not npz.exists() or npz.stat().st_mtime < files[name].stat().st_mtime:
            subprocess.run([sys.executable, "-m", "vaplan", "convert", str(files[name]), str(npz)], check=True,
                           capture_output=True, timeout=3600)
        files[f"{name}-npz"] = npz
    return files


def _row(name, median, target, baseline=None, ratio=None, note=""):
    return {"benchmark": name, "median_s": median, "target": target, "baseline": baseline, "ratio": ratio, "note": note}


def bench_big_files() -> list[dict]:
    files = _files()
    load = os.getloadavg()[0]
    rows = []
    values = {}
    for name in ("acyclic", "loops"):
        values[name] = _child("check", files[name])["value"]
        values[f"{name}-npz"] = _child("check", files[f"{name}-npz"])["value"]
    times = {}
    for name, path in files.items():  # alternating the files: the machine's load falls on each alike
        times[name] = _timed("vaplan", path, REPEATS)
    stdlib = {name: _timed("stdlib", files[name], REPEATS) for name in ("acyclic", "loops")}
    mb = {name: path.stat().st_size / 1e6 for name, path in files.items()}
    for name, target, extra in (("acyclic", "<= 5 s", ""), ("loops", "<= 10 s, <= 4 GB",
                                                             "; 10 % retries, 10 % restarts (failure_to)")):
        med, rss, ts, cpu = times[name]
        base, base_rss, _, base_cpu = stdlib[name]
        rows.append(_row(f"load JSON, {BIG:,} nodes{' with loops' if name == 'loops' else ''} ({mb[name]:.0f} MB)",
                         med, target, "json.loads of the same bytes", base / med,
                         f"{cpu:.2f} CPU s, peak RSS {rss / 2**30:.2f} GB (json.loads {base:.2f} s, {base_cpu:.2f} "
                         f"CPU s, {base_rss / 2**30:.2f} GB){extra}; {min(ts):.2f}-{max(ts):.2f} s over {REPEATS} "
                         f"fresh processes; load average {load:.1f}"))
    check = _timed("cli-check", files["loops"], REPEATS)
    med, rss, ts, cpu = check
    rows.append(_row(f"vaplan check, {BIG:,} nodes with loops (JSON)", med, "<= 10 s, <= 4 GB (as the load)",
                     "the load alone, same file", med / times["loops"][0],
                     f"{cpu:.2f} CPU s, peak RSS {rss / 2**30:.2f} GB (lint, the loop checks and the summary from "
                     f"the arrays); {min(ts):.2f}-{max(ts):.2f} s over {REPEATS} fresh processes"))
    for name in ("acyclic", "loops"):
        key = f"{name}-npz"
        med, rss, ts, cpu = times[key]
        same = values[key] == values[name]
        rows.append(_row(f"load .vaplan.npz, {BIG:,} nodes{' with loops' if name == 'loops' else ''} ({mb[key]:.0f} MB)",
                         med, "<= 2 s", "the JSON file of the same task", times[name][0] / med,
                         f"{cpu:.2f} CPU s, peak RSS {rss / 2**30:.2f} GB; E(start) equal to the JSON file's: "
                         f"{same}; {min(ts):.2f}-{max(ts):.2f} s over {REPEATS} fresh processes"))
    return rows


def bench_yaml() -> list[dict]:
    """YAML at 10,000 nodes (the big-file readers are JSON and npz; a YAML file is refused past
    :data:`vaplan.model.MAX_YAML_EVENTS` parser events, ~15,000 nodes of this graph), against the same
    task as JSON."""
    import vaplan
    from vaplan.model import write_task
    from vaplan.testing import write_layered_json

    n = min(10_000, BIG)
    CACHE.mkdir(exist_ok=True)
    src = CACHE / f"layered_{n}.json"
    if not src.exists():
        write_layered_json(src, n_nodes=n, width=100, n_subtasks=100, seed=1)
    yml = CACHE / f"layered_{n}.yaml"
    if not yml.exists():
        write_task(vaplan.load_task(src), yml)
    y, _, ys, y_cpu = _timed("vaplan", yml, REPEATS)
    j, _, _, _ = _timed("vaplan", src, REPEATS)
    return [_row(f"load YAML, {n:,} nodes ({yml.stat().st_size / 1e6:.1f} MB)", y, "(out of scope at 1e6; stated)",
                 "the JSON file of the same task", y / j,
                 f"{y_cpu:.2f} CPU s; JSON {j:.3f} s; {y_cpu / n * 1e6:.0f} CPU s per million nodes if linear; "
                 f"{min(ys):.2f}-{max(ys):.2f} s over {REPEATS} fresh processes")]


def run() -> list[dict]:
    return bench_big_files() + bench_yaml()


if __name__ == "__main__":
    for r in run():
        print(json.dumps(r))
