"""The console under hostile or careless input: tokens that could never match, filters past int64,
huge and deeply nested JSON, overflowing what-if values, long fault reasons, upload limits, and each
task's Data page showing only its own trials (starlette TestClient against the real app)."""

import json
import subprocess
import sys

import pytest
from test_web_api import CHAIN, TestClient, _wait

import vaplan
from vaplan.errors import InputError
from vaplan.web import create_app

#: Another task: its own name and graph (the goal is node ``done``), so the store tells their trials apart.
OTHER = CHAIN.replace("name: chain", "name: other").replace("to: g,", "to: done,").replace("  g: {goal: true}",
                                                                                          "  done: {goal: true}")


def _task(text=CHAIN):
    return vaplan.loads_task(text, source="chain.yaml")


@pytest.fixture
def client():
    with TestClient(create_app(tasks=[_task()], warm=False)) as c:
        yield c


def _tid(c, name="chain"):
    return next(t["id"] for t in c.get("/api/tasks").json()["tasks"] if t["name"] == name)


@pytest.mark.parametrize("token, why", [(" tok", "whitespace"), ("tok\n", "whitespace"), ("tök€n", "Latin-1"),
                                        ("to\x01k", "control"), ("  ", "empty")])
def test_tokens_that_cannot_match_are_refused_at_start(token, why):
    with pytest.raises(InputError, match=why):
        create_app(tasks=[_task()], token=token, warm=False)
    p = subprocess.run([sys.executable, "-m", "vaplan", "serve", "--token", token, "--port", "0"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and why in p.stderr and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


def test_latin1_token_still_works():
    app = create_app(tasks=[_task()], token="café-token", warm=False)
    with TestClient(app) as c:
        assert c.get("/api/info", headers={"X-Vaplan-Token": "café-token".encode("latin-1")}).status_code == 200
        assert c.get("/api/info", headers={"Authorization": "Bearer wrong"}).status_code == 401


def test_data_filters_past_int64_are_400(tmp_path):
    from vaplan.data import open_store

    store = str(tmp_path / "s.db")
    open_store(store).close()
    with TestClient(create_app(tasks=[_task()], store=store, warm=False)) as c:
        tid = _tid(c)
        for v in ("9" * 20, "9" * 5000, "-" + "9" * 25, "x"):
            r = c.get(f"/api/data/trials?task={tid}&level={v}")
            assert r.status_code == 400 and len(r.json()["error"]) < 300, r.text


@pytest.mark.parametrize("body", [
    '{"changes": {"nodes.a.manual.cost": ' + "9" * 5000 + "}}",
    '{"changes": ' + "[" * 100_000 + "]" * 100_000 + "}",
    '{"changes": {"nodes.a.manual.cost": 1e308, "nodes.b.manual.cost": 1e308, "nodes.a.manual.failure_cost": 1e308}}',
    '{"changes": {"nodes.a.manual.cost": 1e400}}',
])
def test_hostile_json_is_a_one_line_error_never_a_500(client, body):
    tid = _tid(client)
    r = client.post(f"/api/tasks/{tid}/plan", content=body, headers={"content-type": "application/json"})
    assert r.status_code in (400, 413, 422), r.text
    assert "error" in r.json() and "Infinity" not in r.text and "NaN" not in r.text


def test_websocket_survives_hostile_messages(client):
    tid = _tid(client)
    with client.websocket_connect("/ws", subprotocols=["vaplan"]) as ws:
        assert ws.receive_json()["type"] == "hello"
        for text in ("[" * 100_000 + "]" * 100_000, '{"type": "whatif", "seq": 1, "x": ' + "9" * 5000 + "}",
                     "not json"):
            ws.send_text(text)
            msg = ws.receive_json()
            assert msg["type"] == "error", msg
        ws.send_text(json.dumps({"type": "whatif", "seq": 2, "task": tid,
                                 "changes": {"nodes.a.manual.cost": 1e308, "nodes.b.manual.cost": 1e308,
                                             "nodes.a.autonomous.cost": 1e308, "nodes.b.autonomous.cost": 1e308}}))
        raw = ws.receive_text()
        assert "Infinity" not in raw and json.loads(raw)["type"] == "plan_error"
        ws.send_json({"type": "ping", "seq": 3})
        assert ws.receive_json() == {"type": "pong", "seq": 3}  # still connected


def test_concurrent_uploads_are_limited(client):
    console = client.app.app.state.console
    held = 0
    while console.upload_slots.acquire(blocking=False):  # as many uploads as allowed are parsing
        held += 1
    try:
        r = client.post("/api/tasks?name=x.yaml", content=CHAIN.encode())
        assert r.status_code == 429 and "uploads at a time" in r.json()["error"]
    finally:
        for _ in range(held):
            console.upload_slots.release()
    assert held == console.max_concurrent_uploads
    assert client.post("/api/tasks?name=x.yaml", content=CHAIN.encode()).status_code == 201


def test_fault_reason_and_log_entries_are_cut_once(tmp_path):
    from vaplan.sim import SimulatedModules
    from vaplan.web.hub import MAX_LOG_TEXT
    from vaplan.web.operator_desk import MAX_REASON

    app = create_app(tasks=[_task()], modules_factory=lambda t: SimulatedModules(t, seed=1), speed=0.0, warm=False)
    with TestClient(app) as c:
        tid = _tid(c)
        c.post("/api/run/start", json={"task": tid, "a_l": 0, "unattended": True})
        prompt = _wait(lambda: c.get("/api/run").json()["prompt"])
        c.post("/api/run/answer", json={"prompt": prompt["id"], "outcome": "fault", "reason": "r" * 200_000})
        assert app.app.state.console.run.wait(10)
        snap = c.get("/api/run").json()
        assert all(len(e["text"]) <= MAX_LOG_TEXT + 40 for e in snap["log"])
        texts = [e["text"] for e in snap["log"] if "rrrr" in e["text"]]
        assert texts and all(t.count("r" * MAX_REASON) == 1 and "r" * (MAX_REASON + 1) not in t for t in texts)
        assert len(json.dumps(snap)) < 100_000


def test_data_page_shows_each_task_its_own_trials(tmp_path):
    from vaplan.data import open_store, synth

    mine, other = _task(), _task(OTHER)
    store = str(tmp_path / "d.db")
    st = open_store(store)
    st.add_table(synth(mine, trials=30, seed=3, levels="all", trial_prefix="m-"), task=mine)
    st.add_table(synth(other, trials=20, seed=4, levels="all", trial_prefix="o-"), task=other)
    st.close()
    with TestClient(create_app(tasks=[mine, other], store=store, warm=False)) as c:
        for name, n, prefix in (("chain", 30, "m-"), ("other", 20, "o-")):
            tr = c.get(f"/api/data/trials?task={_tid(c, name)}").json()
            assert tr["total"] == n and all(r["trial_id"].startswith(prefix) for r in tr["trials"])
        assert c.get("/api/data/trials").json()["total"] == 50  # no task chosen: every trial


def test_console_runs_record_their_task(tmp_path):
    from vaplan.data import open_store
    from vaplan.sim import SimulatedModules

    store = str(tmp_path / "t.db")
    app = create_app(tasks=[_task(), _task(OTHER)], store=store, speed=0.0, warm=False,
                     modules_factory=lambda t: SimulatedModules(t, seed=1))
    with TestClient(app) as c:
        c.post("/api/run/start", json={"task": _tid(c, "other"), "a_l": 2, "trials": 2, "unattended": True})
        assert app.app.state.console.run.wait(20)
        assert c.get(f"/api/data/trials?task={_tid(c, 'chain')}").json()["total"] == 0
        assert c.get(f"/api/data/trials?task={_tid(c, 'other')}").json()["total"] == 2
    st = open_store(store)
    assert {p["task_name"] for p in st.trial_tasks()} == {"other"}
    st.close()


def test_upload_parse_time_is_bounded(client):
    console = client.app.app.state.console
    console.parse_timeout = 1e-4
    big = CHAIN + "".join(f"# {'x' * 60}\n" for _ in range(20_000))  # slow enough to pass the deadline
    r = client.post("/api/tasks?name=big.yaml", content=big.encode())
    assert r.status_code == 422 and "to parse" in r.json()["error"]
    _wait(lambda: console.upload_slots.acquire(blocking=False) and (console.upload_slots.release() or True))
    console.parse_timeout = 10.0
    assert client.post("/api/tasks?name=x.yaml", content=CHAIN.encode()).status_code == 201
