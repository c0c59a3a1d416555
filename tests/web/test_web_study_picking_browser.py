"""The Study page on the simulated MuJoCo picking cell in a real browser (Debian's chromium via
Playwright): two pseudonymous operators, a training trial, a data phase of one round (the
all-autonomous and the all-manual plan: every module in both modes), validation of levels 0 and 5
with a NASA-TLX form after each level. The scripted person answers every manual module through the
cell's teleop widget (``/cell/``, shown in the Study page): a click on the HUD's detected object in
P3, the widget's *done* key (``d``) elsewhere. The server (``vaplan serve --study``, a real
process) is killed mid-validation with a manual module up and started again: the study resumes at
the trial cut short, nothing lost or duplicated (ledger and store rows counted), and the report's
tables match a fit computed directly from the store."""

from __future__ import annotations

import json

import pytest
import yaml

from support import require_module, wait_until
from support.study_page import Server, chromium, click, count_rows, data, drive, sign_in
from vaplan.cli import main

sync_api = require_module("playwright.sync_api")
require_module("uvicorn")
require_module("pyarrow")
require_module("mujoco")
require_module("cv2")

pytestmark = [pytest.mark.timeout(600), pytest.mark.slow, pytest.mark.browser]


@pytest.fixture(scope="module")
def browser():
    with chromium("vaplan-study-cell-chromium-") as ctx:
        yield ctx


def _widget(pg):
    """The teleop widget's HUD as the page shows it: ``(subtask, autonomous, detection)`` or None
    when the widget is not up."""
    if not pg.is_visible("#teleop"):
        return None
    frame = pg.frame_locator("#teleop")
    try:
        d = frame.locator("body").evaluate("b => ({...b.dataset})", timeout=2000)
    except sync_api.Error:
        return None
    if d.get("ready") != "1":
        return None
    return d


class Person:
    """The scripted person and experimenter: answer the owed form, start the next trial, and do the
    manual subtask the widget shows."""

    def __init__(self, pg):
        self.pg = pg
        self.manual = 0  # manual subtasks answered in the widget

    def _centre(self, frame, hud) -> bool:
        """P1 (centre the camera over an object): hold the arrow keys towards the HUD's detection
        while it is more than 3 px off the reticle; False once it is centred (or none is seen)."""
        if hud.get("mode") != "xy" or not hud.get("detection"):
            return False
        det = json.loads(hud["detection"])
        ex, ey = det["x"] - (float(hud["width"]) - 1) / 2, -(det["y"] - (float(hud["height"]) - 1) / 2)
        if max(abs(ex), abs(ey)) < 3:
            return False
        keys = [k for k, e in (("ArrowRight", ex), ("ArrowLeft", -ex), ("ArrowUp", ey), ("ArrowDown", -ey)) if e > 1.5]
        body = frame.locator("body")
        for k in keys:
            body.press(k, delay=max(30, min(450, int(18 * max(abs(ex), abs(ey))))))
        self.pg.wait_for_timeout(250)
        return True

    def step(self) -> bool:
        pg = self.pg
        if data(pg, "owed"):
            click(pg, "#forms button[data-submit]", sync_api.TimeoutError)
        elif data(pg, "running"):
            hud = _widget(pg)
            if hud is None or hud.get("autonomous") != "0" or not hud.get("subtask"):
                return False
            frame = pg.frame_locator("#teleop")
            try:
                if hud["subtask"] == "P3":  # select the object: a click on the detection the HUD marks
                    if not hud.get("detection"):
                        return False
                    det = json.loads(hud["detection"])
                    ov = frame.locator("#ov")
                    cw = ov.evaluate("e => e.clientWidth")
                    ch = ov.evaluate("e => e.clientHeight")
                    k_x, k_y = cw / float(hud["width"]), ch / float(hud["height"])
                    ov.click(position={"x": det["x"] * k_x, "y": det["y"] * k_y}, timeout=3000)
                else:  # focus the widget (a click off P3 selects nothing)
                    frame.locator("#ov").click(position={"x": 5, "y": 5}, timeout=3000)
                    if hud["subtask"] == "P1" and self._centre(frame, hud):
                        return True
                    frame.locator("body").press("d", timeout=3000)  # the widget's done key
            except sync_api.Error:  # the widget went away under the action (the trial moved on)
                return True
            self.manual += 1
            pg.wait_for_timeout(500)
            return True
        elif data(pg, "next") and pg.is_enabled("#start-btn"):
            click(pg, "#start-btn", sync_api.TimeoutError)
        else:
            return False
        pg.wait_for_timeout(300)
        return True


def test_a_picking_cell_study_in_the_browser_survives_a_killed_server(browser, tmp_path, capsys, monkeypatch):
    d = tmp_path / "study"
    assert main(["study", "init", str(d), "--task", "bin_picking_uncluttered", "--cell", "uncluttered",
                 "--operators", "2", "--training", "1", "--rounds", "1", "--validation-trials", "1",
                 "--levels", "4,5"]) == 0
    doc = yaml.safe_load((d / "study.yaml").read_text())
    doc["operators"] = ["p-ana", "p-ben"]  # the protocol's own pseudonymous ids
    data_phase = next(p for p in doc["phases"] if p["name"] == "data")
    doc["plans"]["m_P1"] = ["P2", "P3", "P4", "P5"]  # P1 (centre over an object) by the person
    doc["phases"][0]["plans"] = ["m_P1"]
    data_phase["plans"] = ["auto", "m_P1"]
    (d / "study.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    capsys.readouterr()

    from vaplan.study import open_study

    with open_study(d) as st:
        cut = next(s.trial_id for s in st.slots["p-ana"] if s.phase == "validation" and s.level == 4)
    srv = Server(d)
    pg = browser.new_page()
    pg.set_viewport_size({"width": 1200, "height": 1400})
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    person = Person(pg)
    try:
        pg.goto(srv.url)
        pg.wait_for_selector("body[data-ready='1']", timeout=30000)
        sign_in(pg, "p-ana")
        drive(pg, person.step, lambda: "waits for the data phase of p-ben" in pg.inner_text("#wait"), timeout=240)
        sign_in(pg, "p-ben")
        drive(pg, person.step, lambda: data(pg, "next").startswith("p-ben-validation"), timeout=240)
        sign_in(pg, "p-ana")
        pg.wait_for_selector("#fit-table")  # the fit's levels, shown before validation starts
        assert "level 4" in pg.inner_text("#fit-table") and "level 5" in pg.inner_text("#fit-table")
        drive(pg, person.step, lambda: data(pg, "next") == cut, timeout=240)
        click(pg, "#start-btn", sync_api.TimeoutError)
        wait_until(lambda: (lambda h: h and h.get("autonomous") == "0" and h.get("subtask"))(_widget(pg)),
                   timeout=60, what="the validation trial's manual module in the widget")
        answered = person.manual
        srv.kill()  # mid-validation, a manual module up in the widget
        srv.stop()
        srv = Server(d)
        pg.goto(srv.url)
        pg.wait_for_selector("body[data-ready='1']", timeout=30000)
        sign_in(pg, "p-ana")
        assert data(pg, "next") == cut  # the next unrun trial: the one cut short
        drive(pg, person.step, lambda: data(pg, "next") == "" and not data(pg, "owed"), timeout=240)
        sign_in(pg, "p-ben")
        drive(pg, person.step, lambda: data(pg, "complete") == "1" and not data(pg, "owed"), timeout=240)
        assert person.manual > answered > 0
        assert not errors, errors
    finally:
        pg.close()
        srv.stop()

    done, answers, ev = count_rows(d, cut)  # every planned trial done once; the cut-short one never
    assert len(done) == 2 * (1 + 2 + 2)
    with open_study(d) as st:
        task = st.protocol.task
    ops = dict(zip(ev.column("trial_id").to_pylist(), ev.column("operator").to_pylist(), strict=True))
    assert {ops[a["run_id"]] for a in done} == {"p-ana", "p-ben"}
    rows = ev.to_pylist()
    manual = [r for r in rows if r["mode"] == "manual"]
    assert {r["subtask"] for r in manual} >= {"P1"}  # the widget's answers are in the store
    assert any(r["result"] == "success" for r in manual)
    tlx = [a for a in answers if a["form"] == "nasa-tlx" and a["item"] == "raw_tlx"]
    assert len(tlx) == 4 and all(a["value"] == 50.0 for a in tlx)

    # the report's tables against a fit computed directly from the store
    import pyarrow as pa
    import pyarrow.compute as pc

    from vaplan.sim.phases import fit_modules

    monkeypatch.setenv("VAPLAN_PDF", "none")
    assert main(["study", "report", str(d)]) == 0
    rep = json.loads((d / "report.json").read_text())
    data_ids = sorted(a["run_id"] for a in done if a["phase"] == "data")
    _, pooled, _ = fit_modules(task, ev.filter(pc.is_in(ev.column("trial_id"), value_set=pa.array(data_ids))))
    checked = 0
    for r in rep["modules"]["pooled"]:
        got = pooled.get((r["subtask"], r["mode"]))
        if got is None:
            assert r["n"] == 0
            continue
        assert r["n"] == got["n"] and r["success"] == pytest.approx(got["p"])
        assert r["time"] == pytest.approx(got["cost"])
        checked += 1
    assert checked >= 5
    fit = json.loads((d / "fit.json").read_text())["pooled"]
    for r in rep["levels"]["pooled"]["levels"]:
        costs = [a["cost"] for a in done if a["phase"] == "validation" and a["level"] == r["level"]]
        assert r["n"] == len(costs) == 2 and r["measured"] == pytest.approx(sum(costs) / len(costs))
        assert r["predicted"] == pytest.approx(fit["levels"][r["level"]]["expected_cost"])
