"""The task loader's contract under fuzzing: for any file -- random bytes, random text, random
JSON/YAML values, a valid task with random edits, YAML syntax spliced into a valid file -- ``vaplan
check`` (and ``levels --json`` after a success) either succeeds or exits 2 with one line per
problem (:mod:`support.fuzz`). ``make bench`` runs 10,000 inputs (``benchmarks/bench_fuzz.py``);
``VAPLAN_FUZZ_EXAMPLES`` sets the number here."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from hypothesis import HealthCheck, given, settings

from support.fuzz import check_file, task_files

EXAMPLES = int(os.environ.get("VAPLAN_FUZZ_EXAMPLES", "300"))


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                       HealthCheck.data_too_large])
@given(file=task_files())
def test_the_loader_succeeds_or_says_what_is_wrong(work, file):
    data, suffix = file
    check_file(data, suffix, work)


@pytest.mark.parametrize("data, suffix, lines", [
    (b"\xff\xfe\x00garbage", ".yaml", 1),
    (b"name: t\nstart: S\nsubtasks: {}\nnodes: {S: {fixed: {cost: " + b"9" * 5000 + b", next: []}}}\n", ".yaml", 1),
    (b'{"name": 1, "start": null, "subtasks": [], "nodes": {"a": {"goal": "yes"}}}', ".json", 5),
])
def test_a_real_process_prints_one_line_per_problem(tmp_path, data, suffix, lines):
    p = tmp_path / f"t{suffix}"
    p.write_bytes(data)
    r = subprocess.run([sys.executable, "-m", "vaplan", "check", str(p)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    got = r.stderr.strip().splitlines()
    assert len(got) == lines and all(ln.startswith(f"vaplan: error: {p}: ") for ln in got), r.stderr
