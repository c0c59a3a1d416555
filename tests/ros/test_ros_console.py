"""``vaplan serve --ros1``: the console shows and drives a running ROS executive (all in real
processes: master, module servers, executive, console)."""

from __future__ import annotations

import json
import subprocess
import time
import urllib.error
import urllib.request

import pytest
from ros_helpers import TASK, VAPLAN, stop

from support import wait_until
from vaplan.ros.master import free_port

pytestmark = pytest.mark.slow


def _get(base: str, path: str):
    with urllib.request.urlopen(base + path, timeout=10) as r:
        return json.loads(r.read())


def _post(base: str, path: str, doc) -> tuple[int, dict]:
    req = urllib.request.Request(base + path, data=json.dumps(doc).encode(), method="POST",
                                 headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read())


def test_console_shows_and_drives_the_ros_executive(module_server, ros_env, tmp_path):
    port = free_port()
    base = f"http://127.0.0.1:{port}/ros/"
    console = subprocess.Popen([*VAPLAN, "serve", "--ros1", "--port", str(port)], env=ros_env,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ex = None
    try:
        def up() -> bool:
            try:
                return _get(base, "state") is not None
            except OSError:
                return False

        wait_until(up, timeout=60, what="the console")
        assert "ROS executive" in urllib.request.urlopen(base, timeout=10).read().decode()
        code, doc = _post(base, "command", {"command": "jump"})
        assert code == 422 and "command must be one of 'hold', 'resume', 'stop'" in doc["error"]
        code, doc = _post(base, "level", {"level": -1})
        assert code == 422 and "level must be an integer >= 0" in doc["error"]
        ex = subprocess.Popen([*VAPLAN, "ros", "executive", str(TASK), "--vap", "0", "--manual", "operator",
                               "--store", str(tmp_path / "t.db"), "--wait-subscribers", "10"], env=ros_env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        wait_until(lambda: _get(base, "state")["connected"], timeout=60, what="the executive's state")
        answered, held = set(), False
        end = time.monotonic() + 90
        while ex.poll() is None and time.monotonic() < end:
            s = _get(base, "state")
            if s["prompt"] and (s["trial_id"], s["node"]) not in answered:
                assert s["mode"] == "manual" and s["successors"]
                if not held:
                    held = True
                    assert _post(base, "command", {"command": "hold"}) == (200, {"sent": "hold"})
                    wait_until(lambda: _get(base, "state")["status"] == "holding", what="holding", timeout=20)
                    _post(base, "command", {"command": "resume"})
                answered.add((s["trial_id"], s["node"]))
                assert _post(base, "answer", {"answer": "ok"})[0] == 200
            time.sleep(0.05)
        out, err = ex.communicate(timeout=30)
        assert ex.returncode == 0, err
        trial = json.loads(out.splitlines()[0])
        assert trial["result"] == "success" and len(answered) == 3  # A_L 0: all three subtasks manual
        wait_until(lambda: _get(base, "state")["status"] == "finished", what="the final state", timeout=20)
        kinds = [e["kind"] for e in _get(base, "events")]
        assert kinds[0] == "trial-begin" and kinds[-1] == "trial-end"
        assert kinds.count("execution") == trial["n_events"] and "hold" in kinds and "resume" in kinds
    finally:
        if ex is not None:
            stop(ex, timeout=10)  # reaped and its pipes closed even when the test failed
        stop(console, timeout=30)
