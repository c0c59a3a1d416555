"""``vaplan simulate --workers N``: the workers exit when the parent dies, even by ``kill -9``."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest

from support import require, wait_until

TASK = """
format: vaplan/1
name: long chain
start: a
subtasks: {A: first, B: second}
nodes:
  a: {subtask: A, autonomous: {cost: 1, next: [{to: b, p: 0.9}], failure_cost: 10},
      manual: {cost: 4, next: [{to: b, p: 0.99}], failure_cost: 10}}
  b: {subtask: B, autonomous: {cost: 2, next: [{to: g, p: 0.6}], failure_cost: 10},
      manual: {cost: 3, next: [{to: g, p: 0.95}], failure_cost: 10}}
  g: {goal: true}
"""


def _children(pid: int) -> set[int]:
    out = set()
    try:
        for tid in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{tid}/children") as fh:
                out |= {int(x) for x in fh.read().split()}
    except OSError:
        pass
    return out


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(") ")[-1][0] != "Z"
    except OSError:
        return False


@pytest.mark.timeout(180)
def test_workers_exit_when_the_parent_is_killed(tmp_path):
    require(os.path.exists("/proc/self/task"), "Linux /proc")
    task = tmp_path / "t.yaml"
    task.write_text(TASK)
    p = subprocess.Popen([sys.executable, "-m", "vaplan", "simulate", str(task), "--optimal", "--trials",
                          "5000000", "--workers", "2", "--store", str(tmp_path / "s.db"), "--quiet"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    workers: set[int] = set()
    try:
        def started() -> set[int]:
            alive = {c for c in _children(p.pid) if _alive(c)}
            return alive if len(alive) >= 2 else set()

        workers = wait_until(started, timeout=120, interval=0.1, what="the two workers to start")
        os.kill(p.pid, signal.SIGKILL)
        p.wait(10)
        wait_until(lambda: not any(_alive(w) for w in workers), timeout=15, interval=0.1,
                   what="the orphaned workers to exit")
    finally:
        if p.poll() is None:
            p.kill()
        for w in workers:  # never leave orphans behind, even when the test fails
            if _alive(w):
                os.kill(w, signal.SIGKILL)
