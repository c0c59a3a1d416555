"""Command-line start-up: the wall time of a whole ``vaplan`` process per command.

Rows: ``vaplan --help``, and ``check``, ``levels``, ``cost``, ``optimum`` on a random 20-node task and
on every bundled example, each against ``python -c pass`` and ``python -c "import numpy"`` measured
in the same run (the runs are interleaved, so the machine's noise falls on all of them alike).
Targets (warm caches, quiet machine): ``--help`` <= 0.15 s, ``check`` <= 0.25 s, ``levels`` /
``cost`` / ``optimum`` on a bundled example <= 0.4 s.

``python -m benchmarks.bench_cli --imports`` prints where each command's start-up goes instead:
``python -X importtime`` summed per top-level package (self time of every module under it).
"""

from __future__ import annotations

import json
import os
import pathlib
import resource
import statistics
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
CACHE = ROOT / "bench-results"
EXAMPLES = ROOT / "examples"
REPEATS = int(os.environ.get("VAPLAN_BENCH_CLI_REPEATS", "7"))

#: command -> target (s) on a bundled example (``--help`` and ``check`` on any task).
TARGETS = {"--help": 0.15, "check": 0.25, "levels": 0.4, "cost": 0.4, "optimum": 0.4}


NUMPY = "python -c 'import numpy'"


def _vaplan() -> list[str]:
    """The console script beside this interpreter (what a user runs), else ``python -m vaplan``."""
    script = pathlib.Path(sys.executable).with_name("vaplan")
    return [str(script)] if script.exists() else [sys.executable, "-m", "vaplan"]


def task_20() -> pathlib.Path:
    """A random acyclic 20-node task with 6 subtasks (written once to ``bench-results/``)."""
    from vaplan.model import parse_task, write_task
    from vaplan.testing import random_task_dict

    CACHE.mkdir(exist_ok=True)
    path = CACHE / "cli_task_20.yaml"
    if not path.exists():
        write_task(parse_task(random_task_dict(20, n_nodes=20, n_subtasks=6), warn=False), path)
    return path


def commands() -> dict[str, list[str]]:
    """Row name -> argv, baselines first."""
    exe = _vaplan()
    out = {"python -c pass": [sys.executable, "-c", "pass"],
           NUMPY: [sys.executable, "-c", "import numpy"],
           "vaplan --help": [*exe, "--help"]}
    files = [task_20(), *sorted(EXAMPLES.glob("*.yaml"))]
    for cmd in ("check", "levels", "cost", "optimum"):
        for f in files:
            out[f"vaplan {cmd} {f.name}"] = [*exe, cmd, str(f)]
    return out


def _time(argv: list[str]) -> tuple[float, float]:
    """Wall and CPU seconds (user + system) of one process running ``argv``."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
    wall = time.perf_counter() - t
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def run(repeats: int = REPEATS) -> list[dict]:
    cmds = commands()
    for argv in cmds.values():  # warm: file caches, byte code, numba's on-disk cache
        _time(argv)
    times: dict[str, list[tuple[float, float]]] = {k: [] for k in cmds}
    for _ in range(repeats):
        for name, argv in cmds.items():
            times[name].append(_time(argv))
    med = {k: statistics.median(w for w, _ in v) for k, v in times.items()}
    cpu = {k: statistics.median(c for _, c in v) for k, v in times.items()}
    t_pass, t_numpy = med["python -c pass"], med[NUMPY]
    rows = [{"benchmark": "cli: python -c pass", "median_s": t_pass, "target": None, "baseline": None,
             "ratio": None, "note": f"cpu {cpu['python -c pass']:.3f} s"},
            {"benchmark": "cli: python -c 'import numpy'", "median_s": t_numpy, "target": None,
             "baseline": "python -c pass", "ratio": t_numpy / t_pass,
             "note": f"cpu {cpu[NUMPY]:.3f} s"}]
    for name, t in med.items():
        if not name.startswith("vaplan"):
            continue
        cmd = name.split()[1]
        on_example = cmd in ("--help", "check") or "cli_task_20" not in name
        target = TARGETS[cmd]
        rows.append({"benchmark": f"cli: {name}", "median_s": t,
                     "target": f"<= {target} s" if on_example else None,
                     "baseline": "python -c 'import numpy'", "ratio": t / t_numpy,
                     "note": f"{t - t_pass:.3f} s over python -c pass; cpu {cpu[name]:.3f} s"
                             + ("" if t <= target or not on_example else "; OVER TARGET")})
    return rows


# -- where the time goes ---------------------------------------------------------------------------
def import_breakdown(argv: list[str]) -> dict[str, float]:
    """Seconds of import per top-level package (``vaplan`` split by subpackage) for one command."""
    env = dict(os.environ, PYTHONPROFILEIMPORTTIME="1")
    err = subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env).stderr
    out: dict[str, float] = {}
    for line in err.splitlines():  # "import time: <self us> | <cumulative us> | <indent><module>"
        self_us = line.partition("|")[0].removeprefix("import time:").strip()
        name = line.rpartition("|")[2].strip()
        if not self_us.isdigit():  # the header line, or a command's own stderr
            continue
        parts = name.split(".")
        key = ".".join(parts[:2]) if parts[0] == "vaplan" else parts[0]
        out[key] = out.get(key, 0.0) + int(self_us) / 1e6
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


def _print_imports(repeats: int = 3) -> None:
    exe = _vaplan()
    ex = EXAMPLES / "disinfection.yaml"
    for label, argv in (("--help", [*exe, "--help"]), ("check", [*exe, "check", str(ex)]),
                        ("levels", [*exe, "levels", str(ex)]), ("cost", [*exe, "cost", str(ex)]),
                        ("optimum", [*exe, "optimum", str(ex)])):
        runs = [import_breakdown(argv) for _ in range(repeats)]
        keys = set().union(*runs)
        got = {k: statistics.median(r.get(k, 0.0) for r in runs) for k in keys}
        got = dict(sorted(got.items(), key=lambda kv: -kv[1]))
        total = sum(got.values())
        top = ", ".join(f"{k} {1000 * v:.0f} ({100 * v / total:.0f} %)" for k, v in list(got.items())[:12])
        print(f"{label:8} imports {1000 * total:.0f} ms (medians of {repeats}): {top}")


if __name__ == "__main__":
    if "--imports" in sys.argv[1:]:
        _print_imports()
    else:
        for r in run():
            print(json.dumps(r))
