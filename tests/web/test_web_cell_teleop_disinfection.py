"""``vaplan serve --cell disinfection`` end to end against a real server on 127.0.0.1: the CLI parses
the flag, the door cell's teleop routes sit behind the console's token, a manual module is handed to
the widget (pushed over the WebSocket, never the console prompt) and answered through
``/cell/command``, and Stop ends a waiting one."""

from __future__ import annotations

import json

import pytest  # noqa: E402

from support import require_module, wait_until  # noqa: E402

require_module("mujoco")
require_module("cv2")
httpx = require_module("httpx")
ws_client = require_module("websockets.sync.client")

from vaplan.cli import build_parser  # noqa: E402
from vaplan.cli.web import app_options  # noqa: E402
from vaplan.web import create_app, encode_subprotocol, start_in_thread  # noqa: E402

pytestmark = [pytest.mark.timeout(180)]
TOKEN = "s3cret"


def test_cli_parses_the_disinfection_cell():
    from vaplan.sim import CELLS
    from vaplan.web import cellview

    for name in CELLS:  # the parser's choices are the registry's cells
        assert build_parser().parse_args(["serve", "--cell", name]).cell == name
    args = build_parser().parse_args(["serve", "--cell", "disinfection", "--cell-seed", "4"])
    opts = app_options(args)
    assert opts["cell"] == "disinfection" and opts["cell_seed"] == 4
    with pytest.raises(SystemExit) as err:
        build_parser().parse_args(["serve", "--cell", "kitchen"])
    assert err.value.code == 2
    args = build_parser().parse_args(["serve", "--cell", "disinfection", "--demo"])
    with pytest.raises(Exception, match="exclusive"):
        app_options(args)
    assert cellview.cell_task("disinfection").name == "ARNA disinfection (average operator)"
    with pytest.raises(ValueError, match=r"--cell: must be one of 'uncluttered', 'cluttered', 'disinfection'"):
        cellview.cell_task("kitchen")


@pytest.fixture(scope="module")
def server():
    args = build_parser().parse_args(["serve", "--cell", "disinfection", "--port", "0", "--demo-speed", "0",
                                      "--token", TOKEN])
    app = create_app(**app_options(args), warm=False)
    srv, url = start_in_thread(app, host="127.0.0.1", port=args.port, token=TOKEN)
    yield url
    srv.should_exit = True
    srv.thread.join(10)


def test_the_door_cell_widget_is_behind_the_token(server):
    ok = {"Authorization": "Bearer " + TOKEN}
    with httpx.Client(base_url=server, timeout=30) as c:
        for path in ("/cell/", "/cell/state"):
            assert c.get(path).status_code == 401
        assert c.post("/cell/command", json={"button": "hold"}).status_code == 401
        assert c.get("/cell/state", headers={"X-Vaplan-Token": "wrong"}).status_code == 401
        page = c.get("/cell/", headers=ok)
        assert page.status_code == 200 and 'id="hud"' in page.text
        hud = c.get("/cell/state", headers=ok).json()
        assert hud["cell"] == "disinfection" and hud["image"].startswith("data:image/png")
        assert set(hud["distances"]) == {"left", "center", "right"} and hud["controls"]["hold"]
        r = c.post("/cell/command", json={"axes": [1, 0, 0]}, headers=ok)
        assert r.status_code == 200 and r.json()["mode"] == "base"
        assert c.post("/cell/command", json={"choice": "door knocker"}, headers=ok).status_code == 400
        assert c.post("/cell/command", json={"button": "warp"}, headers=ok).status_code == 400
        c.post("/cell/command", json={"axes": [0, 0, 0]}, headers=ok).raise_for_status()


def test_a_manual_door_module_is_answered_through_the_widget(server):
    ok = {"Authorization": "Bearer " + TOKEN}
    ws_url = server.replace("http://", "ws://") + "/ws"
    with httpx.Client(base_url=server, timeout=120, headers=ok) as c, \
            ws_client.connect(ws_url, subprotocols=["vaplan", encode_subprotocol(TOKEN)], open_timeout=10) as ws:
        assert json.loads(ws.recv(timeout=10))["type"] == "hello"
        info = c.get("/api/info").json()
        assert info["cell"] == "disinfection" and info["run_available"]
        task = info["tasks"][0]
        # level 0: all manual (the first start may compile the planner's kernels: the generous timeout)
        c.post("/api/run/start", json={"task": task["id"], "a_l": 0}).raise_for_status()
        teleop = None
        while teleop is None:  # the push channel says when the widget is up
            msg = json.loads(ws.recv(timeout=30))
            if msg["type"] == "state":
                teleop = msg["state"].get("teleop")
        assert teleop["url"] == "/cell/" and teleop["subtask"] == "P2" and teleop["node"] == "align"
        hud = c.get("/cell/state").json()
        assert hud["subtask"] == "P2" and hud["autonomous"] is False and hud["mode"] == "base"
        s = c.get("/api/run").json()
        assert s["prompt"] is None and s["node"] == "align"  # waiting for the widget, not the console
        c.post("/cell/command", json={"button": "done"}).raise_for_status()

        def logged():
            s = c.get("/api/run").json()
            return s if any(e["text"].startswith("align manual: ") for e in s["log"]) else None

        s = wait_until(logged, timeout=60, interval=0.1, what="the manual P2 recorded")
        assert not any(e["kind"] == "prompt" for e in s["log"])  # the console never prompted
        c.post("/api/run/stop").raise_for_status()
        s = wait_until(lambda: (lambda s: s if s["status"] == "idle" else None)(c.get("/api/run").json()),
                       timeout=60, interval=0.1, what="the run to stop")
        assert s["teleop"] is None
