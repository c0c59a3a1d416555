"""A ROS 1 study from the Study page, end to end in real processes: a rosmaster on loopback, the
module action servers, the robot's executive node taking trial requests (``vaplan ros executive
--requests``, recording into the study's store) and ``vaplan serve --study`` driven over its HTTP
API by a scripted experimenter and person (manual modules answered on the page). The server is
SIGKILLed mid-validation while a manual module is up and started again: the robot's orphan trial is
stopped, the slot runs again, and every planned trial is done once in the ledger and in the store."""

from __future__ import annotations

import json
import subprocess
import time
import urllib.error
import urllib.request

import pytest
from ros_helpers import TASK, VAPLAN, stop

from support import require_module, wait_until
from support.study_page import Server
from vaplan.cli import main

require_module("uvicorn")
require_module("pyarrow")
pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]

TLX = {"mental": 40, "physical": 20, "temporal": 30, "performance": 10, "effort": 35, "frustration": 15}


def _get(base, path):
    with urllib.request.urlopen(base + path, timeout=10) as r:
        return json.loads(r.read())


def _post(base, path, doc=None):
    req = urllib.request.Request(base + path, data=json.dumps(doc or {}).encode(), method="POST",
                                 headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read())


def _step(base, s):
    """One action of the experimenter and the person on state ``s``."""
    if s["prompt"]:
        assert _post(base, "api/manual", {"result": "success"})[0] == 200
    elif s.get("owed"):
        assert _post(base, "api/answer", {"form": s["owed"][0], "values": TLX})[0] == 200
    elif not s["running"] and s.get("next"):
        assert _post(base, "api/start")[0] == 200, s


def _drive(base, until, timeout=120):
    end = time.monotonic() + timeout
    while True:
        s = _get(base, "api/state")
        assert not s["error"], s["error"]
        if not s["running"] and until(s):
            return s
        assert time.monotonic() < end, f"the session did not get there: {s}"
        _step(base, s)
        time.sleep(0.05)


def _sign_in(base, op):
    code, doc = _post(base, "api/signin", {"operator": op, "consent": True})
    assert code == 200 and doc["operator"] == op, doc


def test_a_ros_study_runs_from_the_study_page_and_resumes_after_a_kill(module_server, ros_env, tmp_path, capsys,
                                                                        monkeypatch):
    monkeypatch.setenv("VAPLAN_PDF", "none")
    d = tmp_path / "s"
    assert main(["study", "init", str(d), "--task", str(TASK), "--cell", "ros1", "--operators", "2",
                 "--training", "0", "--rounds", "1", "--validation-trials", "1", "--levels", "0,3"]) == 0
    capsys.readouterr()
    ex = subprocess.Popen([*VAPLAN, "ros", "executive", str(d / "task.yaml"), "--requests", "--manual", "operator",
                           "--store", str(d / "trials.db"), "--wait-subscribers", "0"], env=ros_env,
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    srv = None
    try:
        assert ex.stdout.readline().startswith("serving trial requests")
        srv = Server(d, env=ros_env)
        base = srv.url
        assert _post(base, "api/start")[1]["error"].endswith("sign an operator in first")
        _sign_in(base, "op1")
        _drive(base, lambda s: s.get("waiting") and "op2" in s["waiting"])
        _sign_in(base, "op2")
        _drive(base, lambda s: (s.get("next") or {}).get("phase") == "validation")
        _sign_in(base, "op1")
        s = _get(base, "api/state")
        assert s["fit"]["levels"] and s["next"]["autonomous"] == s["fit"]["levels"][s["next"]["level"]]["autonomous"]
        cut = s["next"]["trial_id"]
        level = s["next"]["level"]
        if level == 3:  # every subtask autonomous: no manual module to be killed at; take the other level first
            _drive(base, lambda s: s["next"]["trial_id"] != cut)
            cut, level = _get(base, "api/state")["next"]["trial_id"], _get(base, "api/state")["next"]["level"]
        assert level == 0
        assert _post(base, "api/start")[0] == 200
        wait_until(lambda: _get(base, "api/state")["prompt"], timeout=30, what="a manual module on the robot")
        srv.kill()  # mid-validation, the robot's executive waiting for the person
        srv.stop()
        srv = Server(d, env=ros_env)
        base = srv.url
        s = _get(base, "api/state")
        assert s["interrupted_on_start"] == 1
        _sign_in(base, "op1")
        assert _get(base, "api/state")["next"]["trial_id"] == cut  # the same slot again
        _drive(base, lambda s: s["done"] == s["planned"])
        _sign_in(base, "op2")
        _drive(base, lambda s: s["done"] == s["planned"])
        assert _get(base, "api/state")["status"]["complete"]
    finally:
        if srv is not None:
            srv.stop()
        out, err = stop(ex, timeout=30)
    assert ex.returncode == 0, err
    from vaplan.data import open_store
    from vaplan.study import open_study

    with open_study(d) as st:
        status = st.status()
        planned = sum(o["trials_planned"] for o in status["operators"])
        atts = st.attempts()
        done = [a for a in atts if a["state"] == "done"]
        assert status["complete"] and len(done) == planned == len({a["trial_id"] for a in done})
        assert [a["trial_id"] for a in atts if a["state"] == "interrupted"] == [cut]
        slots = {s.trial_id: s for ss in st.slots.values() for s in ss}
    with open_store(str(d / "trials.db"), create=False) as store:
        ev = store.events().to_pylist()
    by_trial = {}
    for e in ev:
        by_trial.setdefault(e["trial_id"], []).append(e)
    # every done attempt is one stored trial, tagged as its slot; the robot's orphan is stored (stopped)
    # under the cut-short attempt's run id, which no count reads
    assert set(by_trial) == {a["run_id"] for a in done} | {cut}
    for a in done:
        rows, slot = by_trial[a["run_id"]], slots[a["trial_id"]]
        assert {(e["operator"], e["condition"], e["trial_index"]) for e in rows} == {
            (slot.operator, a["condition"], slot.trial_index)}
        auto = set((a["autonomous"] or "").split(",")) - {""}
        assert {e["subtask"] for e in rows if e["subtask"] and e["mode"] == "autonomous"} <= auto
        assert not {e["subtask"] for e in rows if e["subtask"] and e["mode"] == "manual"} & auto
        if slot.phase == "validation":
            assert {e["level"] for e in rows} == {slot.level}
    runs = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    assert [r["request"]["trial_id"] for r in runs] == [a["run_id"] for a in atts]  # the cut one ran too
    assert {r["request"]["phase"] for r in runs} == {"data", "validation"}
    assert main(["study", "report", str(d)]) == 0
