"""The Study page's API in process (``create_app(study=DIR)``): sign-in and consent, the place in the
protocol, a manual module answered on the page, the questionnaire a block owes, the break the
protocol asks for, and one-line errors."""

from __future__ import annotations

import time
import warnings

import pytest

from support import require_module, wait_until
from vaplan.cli import main
from vaplan.testing import TOY_TASKS

require_module("pyarrow")
with warnings.catch_warnings():  # starlette 1.x asks for httpx2; httpx works the same here
    warnings.simplefilter("ignore")
    from starlette.testclient import TestClient

from vaplan.web import create_app  # noqa: E402

pytestmark = [pytest.mark.timeout(120)]


@pytest.fixture
def client(tmp_path, capsys):
    task = tmp_path / "pick.yaml"
    task.write_text(TOY_TASKS["pick"])
    d = tmp_path / "s"
    assert main(["study", "init", str(d), "--task", str(task), "--cell", "sampled", "--operators", "2",
                 "--training", "1", "--rounds", "1", "--validation-trials", "1", "--levels", "0,1"]) == 0
    capsys.readouterr()
    with TestClient(create_app(study=str(d), warm=False)) as c:
        c.study_dir = d
        yield c


def _run_trial(c):
    assert c.post("/study/api/start").status_code == 200
    deadline = time.monotonic() + 30
    while True:
        s = c.get("/study/api/state").json()
        if s["prompt"]:
            assert c.post("/study/api/manual", json={"result": "success", "to": s["prompt"]["successors"][0]}).json() \
                == {"ok": True}
        elif not s["running"]:
            return s
        assert time.monotonic() < deadline
        time.sleep(0.02)


def test_a_session_on_the_page(client):
    c = client
    assert "Sign in" in c.get("/study/").text
    r = c.post("/study/api/signin", json={"operator": "op1", "consent": False})
    assert r.status_code == 422 and r.json()["error"] == "consent: the protocol requires the operator's consent"
    r = c.post("/study/api/signin", json={"operator": "op9", "consent": True})
    assert r.status_code == 422 and "unknown operator 'op9'" in r.json()["error"]
    assert c.post("/study/api/signin", json={"operator": "op1"}).status_code == 422
    s = c.post("/study/api/signin", json={"operator": "op1", "consent": True}).json()
    assert s["operator"] == "op1" and s["done"] == 0 and s["next"]["trial_id"] == "op1-training-001"
    assert s["next"]["autonomous"] == [] and s["next"]["then"].startswith("data ")
    assert c.post("/study/api/manual", json={"result": "success"}).status_code == 422  # nothing is waiting
    s = _run_trial(c)
    assert s["last"]["trial_id"] == "op1-training-001" and s["last"]["outcome"] == "success" and s["done"] == 1
    while s["next"] is not None:
        if s["next"]["phase"] == "validation":
            break
        s = _run_trial(c)
    assert s["next"] is None and "waits for the data phase of op2" in s["waiting"]
    r = c.post("/study/api/start")
    assert r.status_code == 422 and "waits for the data phase of op2" in r.json()["error"]
    s = c.post("/study/api/signin", json={"operator": "op2", "consent": True}).json()
    while s["next"]["phase"] != "validation":
        s = _run_trial(c)
    assert s["break"] == "a break after the data phase"  # study.yaml: break_after on the data phase
    assert s["fit"]["rule"] == "pooled" and [lv["level"] for lv in s["fit"]["levels"]] == [0, 1, 2]
    s = _run_trial(c)
    assert s["owed"] == ["nasa-tlx"] and [i["item"] for i in s["forms"]["nasa-tlx"]][:2] == ["mental", "physical"]
    assert c.post("/study/api/start").status_code == 422
    r = c.post("/study/api/answer", json={"form": "nasa-tlx", "values": {"mental": 50}})
    assert r.status_code == 422 and r.json()["error"] == "nasa-tlx.physical: not answered"
    vals = {"mental": 10, "physical": 20, "temporal": 30, "performance": 40, "effort": 50, "frustration": 60}
    s = c.post("/study/api/answer", json={"form": "nasa-tlx", "values": vals}).json()
    assert s["owed"] == [] and s["next"]["phase"] == "validation"
    assert c.post("/study/api/answer", json={"form": "nasa-tlx", "values": vals}).status_code == 422


def test_stop_marks_the_attempt_and_the_trial_comes_again(client):
    c = client
    c.post("/study/api/signin", json={"operator": "op1", "consent": True})
    first = c.get("/study/api/state").json()["next"]["trial_id"]
    c.post("/study/api/start")
    wait_until(lambda: c.get("/study/api/state").json()["prompt"], timeout=20, what="the manual prompt")
    assert c.post("/study/api/stop").json() == {"ok": True}
    wait_until(lambda: not c.get("/study/api/state").json()["running"], timeout=20, what="the trial to end")
    s = c.get("/study/api/state").json()
    assert s["done"] == 0 and s["next"]["trial_id"] == first
    from vaplan.study import open_study

    with open_study(c.study_dir) as st:
        assert [(a["trial_id"], a["state"]) for a in st.attempts()] == [(first, "interrupted")]


def test_the_study_page_is_behind_the_console_token(tmp_path, capsys):
    task = tmp_path / "pick.yaml"
    task.write_text(TOY_TASKS["pick"])
    d = tmp_path / "s"
    assert main(["study", "init", str(d), "--task", str(task), "--cell", "sampled", "--operators", "1"]) == 0
    capsys.readouterr()
    token = "t0ken-for-the-study-page-test"
    with TestClient(create_app(study=str(d), warm=False, token=token)) as c:
        assert c.get("/study/api/state").status_code == 401
        assert c.post("/study/api/signin", json={"operator": "op1", "consent": True}).status_code == 401
        page = c.get("/study/", headers={"Accept": "text/html"})
        assert "protected by a token" in page.text and "/study/" in page.text  # the token page loads the Study page
        ok = c.get("/study/api/state", headers={"X-Vaplan-Token": token})
        assert ok.status_code == 200 and ok.json()["operators"] == ["op1"]
        assert "Sign in" in c.get("/study/", headers={"Authorization": f"Bearer {token}"}).text
