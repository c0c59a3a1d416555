"""The console against hostile clients, over real HTTP (uvicorn on 127.0.0.1, httpx, raw sockets, a
WebSocket client): uploads with numbers past the float range or lone surrogates, clients trickling
an upload's bytes, a YAML parse that overruns, a run started with no console to hold it, cross-site
GETs, teleop commands with NaN and malformed values, NaN over the WebSocket, FastAPI's own error
format, a store URL's password. Each is a 4xx with the one-line ``{"error"}`` body."""

from __future__ import annotations

import json
import os
import socket
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402
from test_web_api import CHAIN  # noqa: E402

from support import require_module, wait_until  # noqa: E402

require_module("fastapi")
httpx = require_module("httpx")
ws_client = require_module("websockets.sync.client")

import vaplan  # noqa: E402
from vaplan.web import create_app, start_in_thread  # noqa: E402

pytestmark = [pytest.mark.timeout(300)]

SECRET = "s3cr3t-Pw"


def _serve(app):
    srv, url = start_in_thread(app, host="127.0.0.1", port=0)
    return srv, url


@pytest.fixture(scope="module")
def console():
    """A console with a simulated executive: ``(app, url)``."""
    from vaplan.sim import SimulatedModules

    app = create_app(tasks=[vaplan.loads_task(CHAIN, source="chain.yaml")], warm=False, speed=0.0,
                     modules_factory=lambda t: SimulatedModules(t, seed=1))
    srv, url = _serve(app)
    yield app, url
    srv.should_exit = True
    srv.thread.join(10)


def _state(app):
    return app.app.state.console


def _tid(c):
    return c.get("/api/tasks").json()["tasks"][0]["id"]


def _strict(text: str):
    """``text`` parsed as JSON that has no ``NaN`` / ``Infinity`` (which Python's parser would take)."""
    def refuse(name):
        raise AssertionError(f"{name} in JSON: {text}")

    return json.loads(text, parse_constant=refuse)


def _one_line_error(r, status):
    assert r.status_code == status, (r.status_code, r.text)
    body = _strict(r.text)
    assert set(body) <= {"error", "problems"} and "\n" not in body["error"], body
    assert "Traceback" not in r.text
    return body["error"]


# -- uploads --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("literal", ["9" * 400, "9" * 5000, "0x" + "f" * 400, "-" + "1_" * 700 + "1"])
def test_numbers_past_the_float_range_in_an_upload_are_422(console, literal):
    app, url = console
    with httpx.Client(base_url=url, timeout=60) as c:
        r = c.post("/api/tasks?name=big.yaml", content=CHAIN.replace("cost: 4,", f"cost: {literal},").encode())
        err = _one_line_error(r, 422)
        assert "big.yaml: nodes.a.manual.cost: must be a finite number" in err and len(err) < 300
        d = _plain_doc()
        d["nodes"]["a"]["manual"]["cost"] = "COST"
        number = "1e999" if literal.startswith("0x") else literal.replace("_", "")  # JSON has no hex
        r = c.post("/api/tasks?name=big.json", content=json.dumps(d).replace('"COST"', number).encode())
        assert "must be a finite number" in _one_line_error(r, 422)


def _plain_doc():
    from vaplan.model import task_to_dict

    return task_to_dict(vaplan.loads_task(CHAIN))


def test_lone_surrogates_in_an_upload_are_422(console):
    app, url = console
    doc = json.dumps(_plain_doc()).replace('"chain"', '"ch\\ud800ain"', 1)
    with httpx.Client(base_url=url, timeout=60) as c:
        err = _one_line_error(c.post("/api/tasks?name=s.json", content=doc.encode()), 422)
        assert "name: not valid Unicode text (a lone surrogate \\ud800)" in err
        text = CHAIN.replace("name: chain", 'name: "ch\\udfffain"')
        err = _one_line_error(c.post("/api/tasks?name=s.yaml", content=text.encode()), 422)
        assert "s.yaml: line 3: not valid Unicode text" in err


def test_several_problems_of_an_upload_are_all_listed(console):
    app, url = console
    bad = CHAIN.replace("p: 0.9}", "p: 1.9}").replace("cost: 3,", "cost: -3,")
    with httpx.Client(base_url=url, timeout=60) as c:
        r = c.post("/api/tasks?name=two.yaml", content=bad.encode())
        assert r.status_code == 422
        body = r.json()
        assert body["error"].endswith("(and 1 more problem)") and len(body["problems"]) == 2
        assert body["problems"][1] == "two.yaml: nodes.b.manual.cost: must be >= 0, got -3"


def _slow_upload(url: str, length: int = 100_000) -> socket.socket:
    host, port = url.removeprefix("http://").split(":")
    s = socket.create_connection((host, int(port)), timeout=30)
    s.sendall(f"POST /api/tasks?name=slow.yaml HTTP/1.1\r\nHost: {host}:{port}\r\n"
              f"Content-Type: application/x-yaml\r\nContent-Length: {length}\r\n\r\nn".encode())
    return s


def test_slow_uploads_hold_no_parse_slot_and_are_cut(console):
    app, url = console
    con = _state(app)
    con.upload_grace, con.min_upload_rate = 2.0, 1e6  # a 100 kB body must arrive within 2.1 s
    slow = [_slow_upload(url) for _ in range(con.max_concurrent_uploads + 1)]
    try:
        time.sleep(0.3)  # the slow bodies are being waited for
        with httpx.Client(base_url=url, timeout=60) as c:
            r = c.post("/api/tasks?name=ok.yaml", content=CHAIN.encode())
            assert r.status_code == 201, r.text  # not 429: the trickling clients hold no slot
        for s in slow:
            s.settimeout(30)
            reply = s.recv(65536).decode("latin-1")
            assert reply.startswith("HTTP/1.1 408"), reply
            body = json.loads(reply.split("\r\n\r\n", 1)[1])
            assert "did not arrive in time" in body["error"]
    finally:
        for s in slow:
            s.close()
        con.upload_grace, con.min_upload_rate = 10.0, 32 * 1024


def test_an_overlong_yaml_parse_stops_itself_and_frees_its_slot(console):
    app, url = console
    con = _state(app)
    big = CHAIN + "".join(f"  n{i}: {{goal: true, x-a: [1, 2, 3, 4]}}\n" for i in range(3000))  # seconds to parse
    con.parse_timeout = 0.2
    try:
        with httpx.Client(base_url=url, timeout=60) as c:
            t0 = time.monotonic()
            r = c.post("/api/tasks?name=big.yaml", content=big.encode())
            answered = time.monotonic() - t0
            err = _one_line_error(r, 422)
            assert "big.yaml: line" in err and "to parse in time" in err
            # the parse stopped before the answer: every slot is free at once
            got = [con.upload_slots.acquire(blocking=False) for _ in range(con.max_concurrent_uploads)]
            for ok in got:
                if ok:
                    con.upload_slots.release()
            assert all(got), (got, answered)
    finally:
        con.parse_timeout = 10.0


# -- the safety hold needs a console ----------------------------------------------------------------------
def test_a_run_starts_only_with_a_console_to_hold_it(console):
    app, url = console
    run = _state(app).run
    with httpx.Client(base_url=url, timeout=60) as c:
        tid = _tid(c)
        err = _one_line_error(c.post("/api/run/start", json={"task": tid, "a_l": 0}), 409)
        assert "no console is connected" in err and '"unattended": true' in err
        assert not run.active and c.get("/api/run").json()["status"] == "idle"
        _one_line_error(c.post("/api/run/start", json={"task": tid, "unattended": "yes"}), 422)
        # asked for explicitly: it runs (nothing holds it until a console has come and gone)
        assert c.post("/api/run/start", json={"task": tid, "a_l": 2, "unattended": True}).status_code == 200
        assert run.wait(30)
        # with a console connected it starts, and the console going away holds it
        ws_url = url.replace("http://", "ws://") + "/ws"
        with ws_client.connect(ws_url, subprotocols=["vaplan"], open_timeout=10) as ws:
            assert json.loads(ws.recv(timeout=10))["type"] == "hello"
            assert c.post("/api/run/start", json={"task": tid, "a_l": 0}).status_code == 200
            wait_until(lambda: c.get("/api/run").json()["prompt"], timeout=30, what="the manual prompt")
        wait_until(lambda: c.get("/api/run").json()["status"] == "holding", timeout=30, what="the hold")
        c.post("/api/run/stop")
        assert run.wait(30)


# -- cross-site requests, GET included ---------------------------------------------------------------------
def test_cross_site_requests_are_refused_for_every_method(console):
    app, url = console
    evil = {"Origin": "http://evil.example"}
    img = {"Sec-Fetch-Site": "cross-site", "Sec-Fetch-Mode": "no-cors", "Sec-Fetch-Dest": "image"}
    other_port = {"Sec-Fetch-Site": "same-site", "Sec-Fetch-Mode": "cors", "Sec-Fetch-Dest": "empty"}
    with httpx.Client(base_url=url, timeout=60) as c:
        tid = _tid(c)
        for path in ("/api/run", "/api/info", f"/api/tasks/{tid}", f"/api/tasks/{tid}/plan.json"):
            for headers in (evil, img, other_port):
                assert _one_line_error(c.get(path, headers=headers), 403) == "cross-origin request refused"
            assert c.get(path).status_code == 200
            assert c.get(path, headers={"Sec-Fetch-Site": "same-origin", "Sec-Fetch-Mode": "cors"}).status_code == 200
        assert c.post("/api/run/start", json={"task": tid}, headers=img).status_code == 403
        # a link followed from another site opens the page (a top-level navigation), nothing else
        nav = {"Sec-Fetch-Site": "cross-site", "Sec-Fetch-Mode": "navigate", "Sec-Fetch-Dest": "document"}
        assert c.get("/", headers=nav).status_code == 200
        assert c.get("/", headers={**nav, "Sec-Fetch-Dest": "iframe"}).status_code == 403


# -- errors in the console's own format ----------------------------------------------------------------------
def test_framework_errors_are_one_line_and_echo_little(console):
    app, url = console
    with httpx.Client(base_url=url, timeout=60) as c:
        tid = _tid(c)
        err = _one_line_error(c.get(f"/api/tasks/{tid}/plan.json?level={'9' * 5000}"), 400)
        assert err.startswith("level: ") and len(err) < 200
        err = _one_line_error(c.get(f"/api/tasks/{tid}/plan.json?level=x"), 400)
        assert "level" in err
        _one_line_error(c.get("/api/no/such/route"), 404)
        _one_line_error(c.get("/api/run/start"), 405)
        _one_line_error(c.post("/api/tasks/nope/plan", json={}), 404)


def test_the_websocket_never_sends_nan(console):
    app, url = console
    ws_url = url.replace("http://", "ws://") + "/ws"
    with ws_client.connect(ws_url, subprotocols=["vaplan"], open_timeout=10) as ws:
        assert json.loads(ws.recv(timeout=10))["type"] == "hello"
        for text in ('{"type": "ping", "seq": NaN}', '{"type": "ping", "seq": Infinity}',
                     '{"type": "ping", "seq": -Infinity}', '{"type": "ping", "seq": 1e999}',
                     '{"type": "whatif", "seq": NaN, "task": "x", "changes": {}}'):
            ws.send(text)
            assert _strict(ws.recv(timeout=10))["type"] == "error"
        ws.send(json.dumps({"type": "ping", "seq": 7}))
        assert json.loads(ws.recv(timeout=10)) == {"type": "pong", "seq": 7}


def test_a_store_password_never_reaches_the_client(tmp_path):
    from vaplan.runtime import open_recorder

    # the Data page's store is down (nothing listens on port 1); runs record elsewhere
    app = create_app(tasks=[vaplan.loads_task(CHAIN)], warm=False, recorder=open_recorder(str(tmp_path / "r.db")),
                     store=f"postgresql://ana:{SECRET}@127.0.0.1:1/trials?password={SECRET}2")
    srv, url = _serve(app)
    try:
        with httpx.Client(base_url=url, timeout=60) as c:
            r = c.get(f"/api/data/trials?task={_tid(c)}")
            assert r.status_code == 422 and SECRET not in r.text and "***" in r.text, r.text
    finally:
        srv.should_exit = True
        srv.thread.join(10)


# -- the teleop widget ------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def cell():
    """A console with the picking cell: ``(app, url, session)``."""
    require_module("mujoco")
    app = create_app(cell="uncluttered", warm=False)
    srv, url = _serve(app)
    yield app, url, app.app.state.cell
    srv.should_exit = True
    srv.thread.join(10)


@pytest.mark.parametrize("body", [
    '{"axes": [NaN, NaN]}', '{"axes": [Infinity, 0]}', '{"axes": [1e999, 0]}', '{"axes": [-Infinity]}',
    '{"axes": []}', '{"axes": [1, 2, 3, 4]}', '{"axes": ["x", 0]}', '{"axes": [true, 0]}', '{"axes": 1}',
    '{"click": [1]}', '{"click": [NaN, 1]}', '{"click": "here"}', '{"reset": Infinity}', '{"reset": 1e400}',
    '{"reset": -1}', '{"reset": 1.5}', '{"reset": "7"}', '{"button": 5}', '{"mode": ["xy"]}',
    '{"button": "' + "b" * 1000 + '"}', "[1, 2]",
])
def test_teleop_commands_are_checked(cell, body):
    app, url, sess = cell
    with httpx.Client(base_url=url, timeout=60) as c:
        before = tuple(sess.axes)
        r = c.post("/cell/command", content=body, headers={"content-type": "application/json"})
        err = _one_line_error(r, 400)
        assert len(err) < 300
        assert tuple(sess.axes) == before  # nothing moved


def test_a_good_stick_command_still_moves(cell):
    app, url, sess = cell
    with httpx.Client(base_url=url, timeout=60) as c:
        assert c.post("/cell/command", json={"axes": [0.5, -2]}).status_code == 200
        assert tuple(sess.axes) == (0.5, -1.0)
        assert c.post("/cell/command", json={"axes": [0, 0]}).status_code == 200


def test_reading_the_cell_changes_nothing_and_cross_site_is_refused(cell):
    app, url, sess = cell
    with httpx.Client(base_url=url, timeout=120) as c:
        t0 = sess.cell.time
        for _ in range(3):
            time.sleep(0.05)
            hud = c.get("/cell/state")
            assert hud.status_code == 200 and "image" in hud.json()
        assert sess.cell.time == t0  # a GET does not advance the simulation
        time.sleep(0.05)
        assert c.post("/cell/state").status_code == 200
        assert sess.cell.time > t0  # the widget's POST does
        t1 = sess.cell.time
        img = {"Sec-Fetch-Site": "cross-site", "Sec-Fetch-Mode": "no-cors", "Sec-Fetch-Dest": "image"}
        for method, path in (("GET", "/cell/state"), ("POST", "/cell/state"), ("POST", "/cell/command")):
            for headers in ({"Origin": "http://evil.example"}, img):
                r = c.request(method, path, headers=headers, json={"button": "done"} if "command" in path else None)
                assert _one_line_error(r, 403) == "cross-origin request refused"
        assert sess.cell.time == t1
