"""The Study page on the MuJoCo picking cell: a trial's manual modules go to the cell's teleop widget
(``/cell/``, mounted by ``--study`` for the protocol's cell), a subtask done there moves the trial on,
and a stopped trial is marked and comes again."""

from __future__ import annotations

import warnings

import pytest

from support import require_module, wait_until
from vaplan.cli import main

require_module("mujoco")
require_module("pyarrow")
with warnings.catch_warnings():  # starlette 1.x asks for httpx2; httpx works the same here
    warnings.simplefilter("ignore")
    from starlette.testclient import TestClient

from vaplan.web import create_app  # noqa: E402

pytestmark = [pytest.mark.timeout(180)]


def test_manual_modules_of_a_study_trial_go_to_the_teleop_widget(tmp_path, capsys):
    d = tmp_path / "s"
    assert main(["study", "init", str(d), "--task", "bin_picking_uncluttered", "--cell", "uncluttered",
                 "--operators", "1", "--training", "1", "--rounds", "1", "--validation-trials", "1",
                 "--levels", "0"]) == 0
    capsys.readouterr()
    with TestClient(create_app(study=str(d), warm=False)) as c:
        c.post("/study/api/signin", json={"operator": "op1", "consent": True}).raise_for_status()
        s = c.get("/study/api/state").json()
        assert s["teleop"] is True and s["next"]["plan"] == "manual"
        c.post("/study/api/start").raise_for_status()

        def subtask():
            hud = c.get("/cell/state").json()
            return hud.get("subtask") if hud.get("autonomous") is False else None

        assert wait_until(subtask, timeout=60, what="P1 handed to the widget") == "P1"
        assert c.get("/study/api/state").json()["prompt"] is None  # the page does not prompt: the widget answers
        c.post("/cell/command", json={"button": "done"}).raise_for_status()
        wait_until(lambda: subtask() not in (None, "P1"), timeout=60, what="the next manual subtask")
        c.post("/study/api/stop").raise_for_status()
        wait_until(lambda: not c.get("/study/api/state").json()["running"], timeout=60, what="the trial to stop")
        s = c.get("/study/api/state").json()
        assert s["done"] == 0 and s["next"]["trial_id"] == "op1-training-001"
    from vaplan.study import open_study

    with open_study(d) as st:
        assert [(a["trial_id"], a["state"]) for a in st.attempts()] == [("op1-training-001", "interrupted")]
