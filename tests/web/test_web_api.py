"""API tests of the console (starlette TestClient against the real app; no mocks)."""

import json
import subprocess
import sys
import warnings

import pytest
from starlette.websockets import WebSocketDisconnect

from support import wait_until

with warnings.catch_warnings():  # starlette 1.x asks for httpx2; httpx works the same here
    warnings.simplefilter("ignore")
    from starlette.testclient import TestClient

import vaplan
from vaplan.web import create_app, encode_subprotocol
from vaplan.web.security import check_bind, host_allowed, is_loopback, token_from_subprotocols

CHAIN = """
format: vaplan/1
name: chain
start: a
subtasks: {P1: first, P2: second}
nodes:
  a: {subtask: P1, autonomous: {cost: 1, next: [{to: b, p: 0.9}], failure_cost: 10},
      manual: {cost: 4, next: [{to: b, p: 0.99}], failure_cost: 10}}
  b: {subtask: P2, autonomous: {cost: 2, next: [{to: g, p: 0.6}], failure_cost: 10},
      manual: {cost: 3, next: [{to: g, p: 0.95}], failure_cost: 10}}
  g: {goal: true}
"""


def _task():
    return vaplan.loads_task(CHAIN, source="chain.yaml")


@pytest.fixture
def client():
    app = create_app(tasks=[_task()], warm=False)
    with TestClient(app) as c:
        yield c


def _tid(c):
    return c.get("/api/tasks").json()["tasks"][0]["id"]


def test_plan_matches_core_planner(client):
    tid = _tid(client)
    plan = client.get(f"/api/tasks/{tid}").json()["plan"]
    ladder = vaplan.levels(_task())
    assert [lv["expected_cost"] for lv in plan["levels"]] == [lv.expected_cost for lv in ladder.levels]
    assert plan["optimal_level"] == ladder.optimal_level
    assert plan["optimum"]["expected_cost"] == vaplan.optimum(_task()).expected_cost
    assert [s["id"] for s in plan["subtasks"]] == ["P1", "P2"]


def test_whatif_replans_like_with_values(client):
    tid = _tid(client)
    ch = {"nodes.b.autonomous.next[0].p": 0.99}
    got = client.post(f"/api/tasks/{tid}/plan", json={"changes": ch}).json()
    want = vaplan.levels(_task().with_values(ch))
    assert [lv["autonomous"] for lv in got["levels"]] == [list(lv.autonomous) for lv in want.levels]
    assert [lv["expected_cost"] for lv in got["levels"]] == pytest.approx([lv.expected_cost for lv in want.levels], rel=1e-12)
    # dropping the change restores the task as loaded
    back = client.post(f"/api/tasks/{tid}/plan", json={"changes": {}}).json()
    assert [lv["expected_cost"] for lv in back["levels"]] == [lv.expected_cost for lv in vaplan.levels(_task()).levels]


@pytest.mark.parametrize("changes, word", [
    ({"nodes.zz.manual.cost": 1}, "not a parameter"),
    ({"nodes.a.manual.cost": "x"}, "finite number"),
    ({"nodes.a.manual.next[0].p": 1.5}, ""),
    ([1, 2], "object"),
])
def test_whatif_rejects_bad_changes(client, changes, word):
    r = client.post(f"/api/tasks/{_tid(client)}/plan", json={"changes": changes})
    assert r.status_code == 422
    assert word in r.json()["error"]


def test_why_reports_switch_effect(client):
    tid = _tid(client)
    w = client.post(f"/api/tasks/{tid}/why", json={"level": 0, "subtask": "P2"}).json()
    assert w["mode"] == "M" and w["switch_to"] == "A"
    assert w["expected_cost_switched"] == pytest.approx(vaplan.expected_cost(_task(), ["P2"]).expected_cost)
    assert w["delta"] == pytest.approx(w["expected_cost_switched"] - w["expected_cost"])
    node = w["nodes"][0]
    assert node["autonomous"]["p"] == pytest.approx(0.6) and node["manual"]["cost"] == 3
    assert {p["path"] for p in node["params"]} >= {"nodes.b.autonomous.next[0].p", "nodes.b.manual.cost"}
    assert client.post(f"/api/tasks/{tid}/why", json={"level": 9, "subtask": "P2"}).status_code == 422


@pytest.mark.parametrize("route, doc, error", [
    ("why", {"level": 9, "subtask": "P2"}, "level: level must be an integer in [0, 2], got 9"),
    ("why", {"level": True, "subtask": "P2"}, "level: level must be an integer in [0, 2], got True"),
    ("plan.json", {"level": "x"}, "level: level must be an integer in [0, 2], got 'x'"),
])
def test_level_errors_name_the_range_and_the_value(client, route, doc, error):
    r = client.post(f"/api/tasks/{_tid(client)}/{route}", json=doc)
    assert r.status_code == 422 and r.json()["error"] == error


def test_plan_json_takes_an_integral_number_as_a_level(client):
    r = client.post(f"/api/tasks/{_tid(client)}/plan.json", json={"level": 1.0})
    assert r.status_code == 200 and r.json()["level"] == 1 and isinstance(r.json()["level"], int)


def test_plan_json_download(client):
    tid = _tid(client)
    r = client.post(f"/api/tasks/{tid}/plan.json", json={"level": 1, "changes": {"nodes.a.manual.cost": 7}})
    assert r.status_code == 200 and "attachment" in r.headers["content-disposition"]
    doc = r.json()
    t = _task().with_values({"nodes.a.manual.cost": 7})
    lv = vaplan.levels(t).levels[1]
    assert doc["level"] == 1 and doc["autonomous"] == list(lv.autonomous)
    assert doc["expected_cost"] == pytest.approx(lv.expected_cost)
    assert doc["changes"] == {"nodes.a.manual.cost": 7}


def test_upload_valid_malformed_oversize():
    app = create_app(max_upload=2000, warm=False)
    with TestClient(app) as c:
        r = c.post("/api/tasks?name=../../etc/chain.yaml", content=CHAIN.encode())
        assert r.status_code == 201, r.text
        assert r.json()["origin"] == "upload: chain.yaml"  # no client path survives
        files = {"file": ("x.yaml", CHAIN.encode(), "application/x-yaml")}
        assert c.post("/api/tasks", files=files).status_code == 201
        bad = c.post("/api/tasks?name=bad.yaml", content=b"name: x\nstart: [unclosed\n")
        assert bad.status_code == 422 and bad.json()["error"].startswith("bad.yaml")
        schema = c.post("/api/tasks?name=s.yaml", content=b"format: vaplan/1\nname: s\nstart: q\nnodes: {}\n")
        assert schema.status_code == 422
        unsafe = c.post("/api/tasks?name=u.yaml", content=b"!!python/object/apply:os.system ['echo hi']\n")
        assert unsafe.status_code == 422
        assert c.post("/api/tasks?name=b.yaml", content=b"\xff\xfe\x00").status_code == 422
        big = c.post("/api/tasks?name=big.yaml", content=b"#" * 2001)
        assert big.status_code == 413
        assert len(c.get("/api/tasks").json()["tasks"]) == 2


def test_token_on_every_http_and_websocket_call():
    app = create_app(tasks=[_task()], token="s3cret tok", warm=False)
    with TestClient(app) as c:
        for path in ("/", "/api/info", "/api/tasks", "/static/app.js", "/api/run"):
            r = c.get(path)
            assert r.status_code == 401, path
        assert c.get("/api/info", headers={"Authorization": "Bearer wrong"}).status_code == 401
        assert c.get("/api/info", headers={"cookie": "token=s3cret tok"}).status_code == 401
        assert c.get("/api/info?token=s3cret%20tok").status_code == 401
        assert c.get("/api/info", headers={"Authorization": "Bearer s3cret tok"}).status_code == 200
        assert c.get("/api/info", headers={"X-Vaplan-Token": "s3cret tok"}).status_code == 200
        page = c.get("/", headers={"accept": "text/html"})
        assert page.status_code == 401 and "token" in page.text and "vaplan" not in page.headers.get("set-cookie", "")
        with pytest.raises(WebSocketDisconnect):
            with c.websocket_connect("/ws") as ws:
                ws.receive_json()
        with pytest.raises(WebSocketDisconnect):
            with c.websocket_connect("/ws", subprotocols=["vaplan", encode_subprotocol("nope")]) as ws:
                ws.receive_json()
        with c.websocket_connect("/ws", subprotocols=["vaplan", encode_subprotocol("s3cret tok")]) as ws:
            assert ws.accepted_subprotocol == "vaplan"  # the token is never echoed
            assert ws.receive_json()["type"] == "hello"
        with c.websocket_connect("/ws", headers={"Authorization": "Bearer s3cret tok"}) as ws:
            assert ws.receive_json()["type"] == "hello"


def test_cross_origin_and_host_guards():
    app = create_app(tasks=[_task()], allowed_hosts=["127.0.0.1", "localhost"], warm=False)
    with TestClient(app, base_url="http://127.0.0.1:8000") as c:
        assert c.get("/api/info").status_code == 200
        assert c.get("/api/info", headers={"host": "evil.example:8000"}).status_code == 403
        r = c.post("/api/run/stop", headers={"origin": "http://evil.example"}, content=b"{}")
        assert r.status_code == 403
        with pytest.raises(WebSocketDisconnect):
            with c.websocket_connect("/ws", headers={"origin": "http://evil.example"}) as ws:
                ws.receive_json()


def test_security_helpers():
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.4")
    check_bind("127.0.0.1", None)
    check_bind("0.0.0.0", "t")
    with pytest.raises(vaplan.InputError, match="--token"):
        check_bind("0.0.0.0", None)
    assert token_from_subprotocols("vaplan, " + encode_subprotocol("a b/c+ü")) == "a b/c+ü"
    assert host_allowed("[::1]:80", frozenset({"::1"})) and not host_allowed("x:1", frozenset({"::1"}))


def test_cli_refuses_non_loopback_without_token():
    p = subprocess.run([sys.executable, "-m", "vaplan", "serve", "--host", "0.0.0.0", "--port", "0"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    assert "--host" in p.stderr and "token" in p.stderr and "Traceback" not in p.stderr
    p = subprocess.run([sys.executable, "-m", "vaplan", "serve", "--task", "no/such.yaml"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "no/such.yaml" in p.stderr


def test_cli_max_upload_is_checked_before_serving(capsys):
    from vaplan.cli import main

    assert main(["serve", "--max-upload", "0"]) == 2
    assert capsys.readouterr().err.strip() == (
        "vaplan: error: --max-upload: max_upload (bytes) must be an integer >= 1, got 0")


def _wait(pred, timeout=10.0):
    return wait_until(pred, timeout=timeout, what="the console state")


@pytest.mark.parametrize("doc, error", [
    ({"trials": 0}, "trials: trials must be an integer in [1, 10000], got 0"),
    ({"trials": 2.5}, "trials: trials must be an integer in [1, 10000], got 2.5"),
    ({"a_l": 3}, "a_l: A_L must be an integer in [0, 2], got 3"),
    ({"a_l": False}, "a_l: A_L must be an integer in [0, 2], got False"),
    ({"policy": "adaptive", "a_l": -1}, "a_l: A_L must be an integer in [0, 2], got -1"),
    ({"policy": "adaptive", "proposal_timeout": 0},
     "proposal_timeout: proposal_timeout must be a number in (0, 3600], got 0"),
])
def test_run_start_errors_name_the_range_and_the_value(doc, error):
    from vaplan.sim import SimulatedModules

    app = create_app(tasks=[_task()], modules_factory=lambda t: SimulatedModules(t, seed=1), speed=0.0, warm=False)
    with TestClient(app) as c:
        r = c.post("/api/run/start", json={"task": _tid(c), **doc})
        assert r.status_code == 422 and r.json()["error"] == error
        assert not app.app.state.console.run.active


def test_run_prompt_level_and_disconnect_hold(tmp_path):
    from vaplan.sim import SimulatedModules

    store = str(tmp_path / "t.db")
    app = create_app(tasks=[_task()], store=store, modules_factory=lambda t: SimulatedModules(t, seed=1),
                     speed=0.0, warm=False)
    with TestClient(app) as c:
        tid = _tid(c)
        with c.websocket_connect("/ws", subprotocols=["vaplan"]) as ws:
            assert ws.receive_json()["type"] == "hello"
            s = c.post("/api/run/start", json={"task": tid, "a_l": 0, "operator": "ana"}).json()
            assert s["policy"] == "vap" and s["a_l"] == 0
            assert c.post("/api/run/start", json={"task": tid}).status_code == 422  # one run at a time
            prompt = _wait(lambda: c.get("/api/run").json()["prompt"])
            assert prompt["node"] == "a" and c.get("/api/run").json()["mode"] == "manual"
            assert c.post("/api/run/level", json={"a_l": 2}).json()["a_l_pending"] == 2
            assert c.post("/api/run/answer", json={"prompt": "stale", "outcome": "success"}).status_code == 422
            assert c.post("/api/run/answer", json={"prompt": prompt["id"], "outcome": "maybe"}).status_code == 422
            c.post("/api/run/answer", json={"prompt": prompt["id"], "outcome": "success"})
            app_run = app.app.state.console.run
            assert app_run.wait(10)
            final = c.get("/api/run").json()
            assert final["status"] == "idle" and final["last_result"]["level"] == 2  # A_L applied at P2
            kinds = [e["kind"] for e in final["log"]]
            assert "prompt" in kinds and "level" in kinds and "event" in kinds
            seen = []
            while len(seen) < 5:
                seen.append(ws.receive_json()["type"])
            assert "state" in seen and "log" in seen
        # recorded into the trial store, visible on the Data page
        trials = c.get(f"/api/data/trials?task={tid}").json()
        assert trials["total"] == 1 and trials["trials"][0]["operator"] == "ana"
        # a dropped console holds the executive; reconnecting restores the prompt
        with c.websocket_connect("/ws", subprotocols=["vaplan"]) as ws:
            ws.receive_json()
            c.post("/api/run/start", json={"task": tid, "a_l": 0})
            _wait(lambda: c.get("/api/run").json()["prompt"])
        held = _wait(lambda: (s := c.get("/api/run").json())["status"] == "holding" and s)
        assert "hold" in app_run.robot.calls
        with c.websocket_connect("/ws", subprotocols=["vaplan"]) as ws:
            hello = ws.receive_json()
            assert hello["state"]["status"] == "holding" and hello["state"]["prompt"] == held["prompt"]
        c.post("/api/run/resume")
        c.post("/api/run/stop")
        assert app_run.wait(10)
        assert c.get("/api/run").json()["last_result"]["status"] == "stopped"


def test_data_endpoints(tmp_path):
    from vaplan.data import open_store, synth

    t = _task()
    store = str(tmp_path / "d.db")
    st = open_store(store)
    st.add_events(synth(t, trials=60, operators=2, seed=3, levels="all").to_pylist(), task=t)
    st.close()
    app = create_app(tasks=[t], store=store, warm=False)
    with TestClient(app) as c:
        tid = _tid(c)
        tr = c.get(f"/api/data/trials?task={tid}&operator=op1").json()
        assert tr["total"] > 0 and {r["operator"] for r in tr["trials"]} == {"op1"}
        fit = c.get(f"/api/data/fit?task={tid}").json()
        m = next(m for m in fit["modes"] if m["node"] == "a" and m["mode"] == "autonomous")
        lo, hi = m["groups"][0]["outcomes"][0]["p_ci"]
        assert lo <= m["groups"][0]["outcomes"][0]["p"] <= hi
        ops = c.get(f"/api/data/operators?task={tid}").json()
        assert {o["group"] for o in ops["operators"]} >= {"all", "op1", "op2"}
        cmp = c.get(f"/api/data/compare?task={tid}&by=operator").json()
        assert {"op1", "op2"} <= {g["key"] for g in cmp["groups"]} and cmp["levels"] == [0, 1, 2]
        assert c.get(f"/api/data/compare?task={tid}&by=bogus").status_code == 422
        assert c.get(f"/api/data/trials?task={tid}&level=x").status_code == 400
    assert json.dumps(cmp)  # JSON-ready


def test_run_adaptive_proposals_approve_and_timeout(tmp_path):
    from vaplan.sim import SimulatedModules

    app = create_app(tasks=[_task()], modules_factory=lambda t: SimulatedModules(t, seed=1), speed=0.0, warm=False)
    better_b = {"nodes.b.autonomous.next[0].p": 0.99}
    with TestClient(app) as c:
        tid = _tid(c)
        run = app.app.state.console.run
        assert c.post("/api/run/update", json={"changes": better_b}).status_code == 422  # no adaptive run
        s = c.post("/api/run/start", json={"task": tid, "trials": 4, "policy": "adaptive", "unattended": True}).json()
        assert s["policy"] == "adaptive"
        prompt = _wait(lambda: c.get("/api/run").json()["prompt"])  # optimal plan: P2 manual
        assert prompt["node"] == "b"
        assert c.post("/api/run/update", json={"changes": {"nodes.b.autonomous.next[0].p": 7}}).status_code == 422
        c.post("/api/run/update", json={"changes": better_b})
        c.post("/api/run/answer", json={"prompt": prompt["id"], "outcome": "success"})
        prop = _wait(lambda: c.get("/api/run").json()["proposal"])  # before trial 2's first node
        assert prop["detail"]["proposed_plan"] == ["P1", "P2"] and "E " in prop["text"]
        assert c.post("/api/run/proposal", json={"proposal": "stale", "approve": True}).status_code == 422
        assert c.post("/api/run/proposal", json={"proposal": prop["id"], "approve": "yes"}).status_code == 422
        assert c.post("/api/run/proposal", json={"proposal": prop["id"], "approve": True}).json()["proposal"] is None
        assert run.wait(10)
        final = c.get("/api/run").json()
        assert final["last_result"]["plan"] == ["P1", "P2"]  # approved: trial 2 ran P2 autonomously
        assert any("approved" in e["text"] for e in final["log"] if e["kind"] == "proposal")
        assert run.executive.policy.proposals[0][1] == "approved"
        # unanswered: declined after the timeout, the plan stays
        c.post("/api/run/start", json={"task": tid, "trials": 4, "policy": "adaptive", "proposal_timeout": 0.3,
                                       "unattended": True})
        prompt = _wait(lambda: c.get("/api/run").json()["prompt"])
        c.post("/api/run/update", json={"changes": better_b})
        c.post("/api/run/answer", json={"prompt": prompt["id"], "outcome": "success"})
        assert _wait(lambda: c.get("/api/run").json()["proposal"])
        prompt = _wait(lambda: c.get("/api/run").json()["prompt"])  # declined: P2 manual again
        assert prompt["node"] == "b" and run.executive.policy.proposals[0][1] == "timeout-declined"
        c.post("/api/run/stop")
        assert run.wait(10)
        assert c.post("/api/run/start", json={"task": tid, "policy": "greedy"}).status_code == 422
