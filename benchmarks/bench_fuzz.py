"""Fuzzing the task loader: 10,000 hostile task files (``tests/support/fuzz.py``: random bytes and
text, random JSON/YAML values, a valid task with random edits, YAML syntax spliced into a valid file)
through ``vaplan check`` (and ``levels --json`` after a success), in process.

Target: every input is a success or exit 2 with one ``vaplan: error:`` line per problem -- a single
contract break fails the benchmark. The row reports the median time per input; the note gives the
number of inputs, how many succeeded, and the wall time. ``VAPLAN_FUZZ_BENCH_EXAMPLES`` changes the
number of inputs.
"""

from __future__ import annotations

import importlib.util
import os
import pathlib
import statistics
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
EXAMPLES = int(os.environ.get("VAPLAN_FUZZ_BENCH_EXAMPLES", "10000"))


def _fuzz_module():
    path = ROOT / "tests" / "support" / "fuzz.py"
    spec = importlib.util.spec_from_file_location("vaplan_test_fuzz", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def run() -> list[dict]:
    from hypothesis import HealthCheck, given, settings

    fuzz = _fuzz_module()
    times: list[float] = []
    codes: list[int] = []
    with tempfile.TemporaryDirectory(prefix="vaplan-fuzz-") as work:

        @settings(max_examples=EXAMPLES, deadline=None, database=None, derandomize=False,
                  suppress_health_check=list(HealthCheck))
        @given(fuzz.task_files())
        def one(file):
            t = time.perf_counter()
            codes.append(fuzz.check_file(file[0], file[1], work))
            times.append(time.perf_counter() - t)

        t0 = time.perf_counter()
        one()  # an AssertionError (a broken contract) or an escaping exception fails the module
        wall = time.perf_counter() - t0
    ok = codes.count(0)
    return [{"benchmark": f"task loader fuzz: {len(codes):,} hostile files through check (+ levels --json)",
             "median_s": statistics.median(times), "target": "every input exits 0 or 2 with one line per problem",
             "baseline": None, "ratio": None,
             "note": f"{len(codes):,} inputs: {ok:,} exit 0, {codes.count(2):,} exit 2; {wall:.0f} s wall"}]
