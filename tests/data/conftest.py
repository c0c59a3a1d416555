"""Fixtures for the trial-data tests: small task files and a kill -9 mid-import check."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pyarrow as pa
import pyarrow.csv as pcsv
import pytest

import vaplan
from support import wait_until
from vaplan.testing import TOY_TASKS

CHAIN = TOY_TASKS["chain"]
HERE = Path(__file__).resolve().parent


@pytest.fixture
def chain_task(tmp_path):
    path = tmp_path / "chain.yaml"
    path.write_text(CHAIN)
    return vaplan.load_task(path)


@pytest.fixture
def chain_path(tmp_path):
    path = tmp_path / "chain.yaml"
    path.write_text(CHAIN)
    return str(path)



@pytest.fixture
def kill_mid_import(tmp_path):
    """``check(store, task)``: import a 1-row file, then kill -9 an import of 120,000 rows in another
    process after its first chunk went in (``paused_import.py``: the store's ``on_chunk``); the store
    must hold the one row and one import, and importing the big file again must add all of it."""
    from vaplan.data import import_file, open_store

    def check(store: str, task) -> None:
        (tmp_path / "first.csv").write_text(
            "trial_id,operator,condition,trial_index,node,subtask,mode,start,end,result,next_node\n"
            "t1,ana,c,1,S,,fixed,0,1,success,a\n"
        )
        with open_store(store) as st:
            import_file(st, str(tmp_path / "first.csv"), task=task)
        n = 120_000
        big = pa.table({
            "trial_id": [f"k{i}" for i in range(n)], "operator": [""] * n, "condition": [""] * n,
            "trial_index": pa.array([1] * n), "node": ["S"] * n, "subtask": [""] * n, "mode": ["fixed"] * n,
            "start": pa.array([0.0] * n), "end": pa.array([1.0] * n), "result": ["success"] * n, "next_node": ["a"] * n,
        })
        pcsv.write_csv(big, str(tmp_path / "big.csv"))
        marker = tmp_path / "paused"
        proc = subprocess.Popen([sys.executable, str(HERE / "paused_import.py"), store, str(tmp_path / "big.csv"),
                                 str(marker)])
        try:
            wait_until(lambda: marker.exists() or proc.poll() is not None, timeout=60, what="the import's first chunk")
            assert marker.exists(), f"the import ended (exit {proc.returncode}) before its first chunk was loaded"
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
        finally:
            if proc.poll() is None:
                proc.kill()
        with open_store(store) as st:
            assert st.count() == 1 and len(st.imports()) == 1
            s = import_file(st, str(tmp_path / "big.csv"))
            assert s.added == n and st.count() == n + 1

    return check

