"""The picking cell on the console's Run page (``vaplan serve --cell``): the teleop widget is exposed
while a manual cell module is up, that module is answered through the teleop endpoints (never the
console prompt), the widget sits behind the console's token, and stop ends a waiting manual module."""

from __future__ import annotations

import warnings

import pytest  # noqa: E402

from support import require_module, wait_until

require_module("fastapi")
require_module("mujoco")
require_module("httpx")

with warnings.catch_warnings():  # starlette 1.x asks for httpx2; httpx works the same here
    warnings.simplefilter("ignore")
    from starlette.testclient import TestClient

from vaplan.cli import build_parser  # noqa: E402
from vaplan.cli.web import app_options  # noqa: E402
from vaplan.web import create_app  # noqa: E402

pytestmark = [pytest.mark.timeout(90)]


def _until(client, cond, timeout=20.0, **headers):
    def ready():
        s = client.get("/api/run", headers=headers).json()
        return s if cond(s) else None

    return wait_until(ready, timeout=timeout, interval=0.03, what="the run state")


def _app(*argv):
    args = build_parser().parse_args(["serve", "--cell", "uncluttered", *argv])
    return create_app(**app_options(args), warm=False)


def test_manual_cell_module_is_answered_through_the_teleop_widget():
    app = _app("--demo-speed", "0")
    with TestClient(app) as c:
        info = c.get("/api/info").json()
        assert info["cell"] == "uncluttered" and info["run_available"]
        task = info["tasks"][0]
        assert task["name"] == "Bin picking (uncluttered)"
        assert c.get("/api/run").json()["teleop"] is None  # nothing up before a run
        c.post("/api/run/start", json={"task": task["id"], "a_l": 0, "unattended": True}).raise_for_status()  # all manual
        s = _until(c, lambda s: s["teleop"] is not None)
        assert s["teleop"]["url"] == "/cell/" and s["teleop"]["node"] == "xy" and s["teleop"]["subtask"] == "P1"
        assert s["mode"] == "manual" and s["prompt"] is None
        page = c.get(s["teleop"]["url"])
        assert page.status_code == 200 and 'id="hud"' in page.text
        hud = c.get("/cell/state").json()
        assert hud["subtask"] == "P1" and hud["autonomous"] is False and hud["image"].startswith("data:image/png")
        # the waiting module is driven by the widget (its mode change shows in the HUD) while the run
        # stays at xy without a console prompt: it waits for the widget, not for the console
        assert c.post("/cell/command", json={"mode": "z"}).json()["mode"] == "z"
        assert c.get("/cell/state").json()["mode"] == "z"
        s = c.get("/api/run").json()
        assert s["node"] == "xy" and s["prompt"] is None
        c.post("/cell/command", json={"button": "done"}).raise_for_status()
        s = _until(c, lambda s: s["node"] not in (None, "xy", "order"))
        texts = [e["text"] for e in s["log"]]
        assert any(t.startswith("xy manual: ") for t in texts), texts
        assert not any(e["kind"] == "prompt" for e in s["log"])  # the console never prompted
        assert s["teleop"] is not None and s["teleop"]["node"] == s["node"]  # the next manual module
        # stop ends the waiting manual module (the session's cancel), the run goes idle
        c.post("/api/run/stop").raise_for_status()
        s = _until(c, lambda s: s["status"] == "idle")
        assert s["teleop"] is None


def test_the_cell_widget_is_behind_the_console_token():
    app = _app("--token", "s3cret")
    with TestClient(app) as c:
        for path in ("/cell/", "/cell/state"):
            assert c.get(path).status_code == 401
        assert c.post("/cell/command", json={"button": "hold"}).status_code == 401
        ok = {"Authorization": "Bearer s3cret"}
        assert c.get("/cell/state", headers=ok).json()["mode"] in ("xy", "z", "roll", "hold")
        assert c.post("/cell/command", json={"button": "hold"}, headers=ok).json()["mode"] == "hold"
        assert c.get("/cell/state", headers={"X-Vaplan-Token": "wrong"}).status_code == 401


def test_teleop_command_bodies_are_capped_and_checked():
    from vaplan.web.routers.teleop import MAX_COMMAND
    from vaplan.web.routers.teleop import create_app as teleop_app

    with TestClient(teleop_app(seed=0)) as c:
        big = b'{"axes": [0, 0], "pad": "' + b"x" * (MAX_COMMAND + 10) + b'"}'
        assert c.post("/command", content=big, headers={"content-type": "application/json"}).status_code == 413
        for body in (b"[" * 2000 + b"]" * 2000, b"{not json", b'"not an object"'):
            r = c.post("/command", content=body, headers={"content-type": "application/json"})
            assert r.status_code in (400, 413), (body[:20], r.status_code)
        r = c.post("/command", json={"button": "mode"})
        assert r.status_code == 200 and r.json()["mode"] == "z"  # the session still answers
