"""One server runs a study directory at a time: a second ``vaplan serve --study DIR`` is a one-line
error (exit 2) that leaves the first server's running trial alone, and the lock of a server killed
with SIGKILL is taken over by the next one (real processes, the sampled cell)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from support import require_module
from support.study_page import Server, server_env, toy_study

httpx = require_module("httpx")
require_module("uvicorn")
require_module("pyarrow")

pytestmark = [pytest.mark.timeout(180)]


def _second(d):
    return subprocess.run([sys.executable, "-m", "vaplan", "serve", "--study", str(d), "--port", "0"],
                          capture_output=True, text=True, env=server_env(), timeout=120)


def test_a_second_server_is_refused_and_a_killed_servers_lock_is_taken_over(tmp_path, capsys):
    d = toy_study(tmp_path)
    capsys.readouterr()
    srv = Server(d)
    try:
        with httpx.Client(base_url=srv.url, timeout=30) as c:
            c.post("api/signin", json={"operator": "op1", "consent": True}).raise_for_status()
            c.post("api/start").raise_for_status()  # a manual module waits on the page
            assert c.get("api/state").json()["running"]["trial_id"] == "op1-training-001"
            r = _second(d)
            assert r.returncode == 2, r
            lines = r.stderr.strip().splitlines()
            assert len(lines) == 1 and "another vaplan serve runs this study" in lines[0], r.stderr
            assert str(d) in lines[0] and f"pid {srv.proc.pid}" in lines[0]
            assert "study page" not in r.stdout
            # the first server's trial is untouched: still running, not marked interrupted
            assert c.get("api/state").json()["running"]["trial_id"] == "op1-training-001"
        from vaplan.study import open_study

        with open_study(d) as st:
            assert [a["state"] for a in st.attempts()] == ["running"]
        srv.kill()  # the lock file stays behind, its holder gone
        srv.stop()
        assert (d / "serve.lock").read_text().strip() == str(srv.proc.pid)
        srv = Server(d)  # takes the stale lock over
        assert (d / "serve.lock").read_text().strip() == str(srv.proc.pid)
        with httpx.Client(base_url=srv.url, timeout=30) as c:
            s = c.get("api/state").json()
            assert s["interrupted_on_start"] == 1 and s["running"] is None
    finally:
        srv.stop()
    from vaplan.study.session import ServeLock

    ServeLock(d).release()  # a stopped server leaves the lock free
