"""The Study page in a real browser (Debian's chromium via Playwright) on a short study: two
pseudonymous operators, a training trial, one data round, validation of two levels with a NASA-TLX
form after each; a scripted person answers the manual modules on the page. The server (``vaplan
serve --study``, a real process) is killed mid-validation and started again: the study resumes at
the same trial, nothing lost or duplicated (ledger and store rows counted)."""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time

import pytest

from support import require, require_module, wait_until
from vaplan.cli import main
from vaplan.testing import TOY_TASKS

CHROMIUM = "/usr/bin/chromium"
sync_api = require_module("playwright.sync_api")
require_module("uvicorn")
require_module("pyarrow")

pytestmark = [pytest.mark.timeout(300), pytest.mark.slow]
ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking"]
SRC = os.path.join(os.path.dirname(__file__), "..", "..", "src")


@pytest.fixture(scope="module")
def browser():
    require(os.path.exists(CHROMIUM), CHROMIUM)
    profile = tempfile.mkdtemp(prefix="vaplan-study-chromium-")
    with sync_api.sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, args=ARGS, headless=True)
        yield ctx
        ctx.close()
    shutil.rmtree(profile, ignore_errors=True)


class Server:
    """``vaplan serve --study DIR`` in its own process (killed with SIGKILL: a crash)."""

    def __init__(self, d, *extra):
        env = dict(os.environ, PYTHONPATH=os.path.abspath(SRC) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        self.proc = subprocess.Popen([sys.executable, "-m", "vaplan", "serve", "--study", str(d), "--port", "0", *extra],
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
        line = ""
        deadline = time.monotonic() + 60
        while "study page" not in line:
            line = self.proc.stdout.readline()
            assert line or self.proc.poll() is None, "the server ended"
            assert time.monotonic() < deadline, "the server did not start"
        self.url = re.search(r"study page: (\S+)", line).group(1)

    def kill(self):
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=20)

    def stop(self):
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.kill()
        self.proc.stdout.close()


def _data(pg, key):
    return pg.evaluate(f"() => document.body.dataset.{key} || ''")


def _idle(pg):
    return not _data(pg, "running")


def _sign_in(pg, op):
    wait_until(lambda: _idle(pg), timeout=30, what="the running trial to end")
    pg.select_option("#operator", op)
    pg.check("#consent")

    def signed():
        if _data(pg, "operator") == op:
            return True
        pg.click("#signin-btn")
        pg.wait_for_timeout(300)
        return _data(pg, "operator") == op

    wait_until(signed, timeout=30, what=f"{op} signed in")


def _click(pg, selector):
    try:
        pg.click(selector, timeout=3000)
    except sync_api.TimeoutError:  # the page re-rendered under the click: the next step looks again
        pass


def _step(pg):
    """One action of the scripted person and experimenter; False when there is nothing to do."""
    if _data(pg, "prompt"):
        _click(pg, "#manual-buttons button[data-success]")
    elif _data(pg, "owed"):
        _click(pg, "#forms button[data-submit]")
    elif _data(pg, "running"):
        pass
    elif _data(pg, "next") and pg.is_enabled("#start-btn"):
        _click(pg, "#start-btn")
    else:
        return False
    pg.wait_for_timeout(350)
    return True


def _drive(pg, until, *, timeout=120):
    deadline = time.monotonic() + timeout
    while not (_idle(pg) and until()):
        assert time.monotonic() < deadline, "the session did not get there"
        if not _step(pg):
            pg.wait_for_timeout(200)


def test_a_killed_server_resumes_the_study_with_nothing_lost_or_doubled(browser, tmp_path, capsys):
    task = tmp_path / "pick.yaml"
    task.write_text(TOY_TASKS["pick"])
    d = tmp_path / "study"
    assert main(["study", "init", str(d), "--task", str(task), "--cell", "sampled", "--operators", "2",
                 "--training", "1", "--rounds", "1", "--validation-trials", "1", "--levels", "0,1"]) == 0
    capsys.readouterr()
    srv = Server(d)
    pg = browser.new_page()
    errors = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    try:
        pg.goto(srv.url)
        pg.wait_for_selector("body[data-ready='1']", timeout=20000)
        pg.select_option("#operator", "op1")
        pg.click("#signin-btn")  # without the consent box: refused
        pg.wait_for_function("() => document.getElementById('signin-err').textContent.includes('consent')")
        _sign_in(pg, "op1")
        _drive(pg, lambda: "waits for the data phase of op2" in pg.inner_text("#wait"))
        _sign_in(pg, "op2")
        _drive(pg, lambda: _data(pg, "next").startswith("op2-validation"))
        _sign_in(pg, "op1")
        pg.wait_for_selector("#fit-table")  # the fit's levels, shown before validation starts
        assert "level 0" in pg.inner_text("#fit-table") and "level 1" in pg.inner_text("#fit-table")
        killed = _data(pg, "next")
        assert killed.startswith("op1-validation")
        _click(pg, "#start-btn")
        wait_until(lambda: _data(pg, "prompt"), timeout=20, what="the validation trial's manual module")
        srv.kill()  # mid-validation, a manual module up
        srv.stop()
        srv = Server(d)
        pg.goto(srv.url)
        pg.wait_for_selector("body[data-ready='1']", timeout=20000)
        _sign_in(pg, "op1")
        assert _data(pg, "next") == killed  # the next unrun trial: the one cut short
        _drive(pg, lambda: _data(pg, "next") == "" and not _data(pg, "owed") and not _data(pg, "running"))
        _sign_in(pg, "op2")
        _drive(pg, lambda: _data(pg, "complete") == "1" and not _data(pg, "owed"))
        assert not errors, errors
    finally:
        pg.close()
        srv.stop()

    from vaplan.data import open_store
    from vaplan.study import open_study

    with open_study(d) as st:
        status = st.status()
        assert status["complete"]
        planned = sum(o["trials_planned"] for o in status["operators"])
        atts = st.attempts()
        done = [a for a in atts if a["state"] == "done"]
        cut = [a for a in atts if a["state"] == "interrupted"]
        assert len(done) == planned and len({a["trial_id"] for a in done}) == planned
        assert [a["trial_id"] for a in cut] == [killed]
        answers = st.answers()
    with open_store(d / "trials.db", create=False) as s:
        stored = set(s.events().column("trial_id").to_pylist())
    assert stored == {a["run_id"] for a in done}  # every done trial once; the cut-short one never
    tlx = [a for a in answers if a["form"] == "nasa-tlx" and a["item"] == "raw_tlx"]
    assert len(tlx) == 4 and all(a["value"] == 50.0 for a in tlx)


def test_with_a_token_the_token_page_opens_the_study_page(browser, tmp_path, capsys):
    task = tmp_path / "pick.yaml"
    task.write_text(TOY_TASKS["pick"])
    d = tmp_path / "study"
    assert main(["study", "init", str(d), "--task", str(task), "--cell", "sampled", "--operators", "1"]) == 0
    capsys.readouterr()
    srv = Server(d, "--token", "a-study-token-0123")
    pg = browser.new_page()
    try:
        pg.goto(srv.url)
        pg.fill("#tok", "a-study-token-0123")
        pg.click("button[type=submit]")
        pg.wait_for_selector("body[data-ready='1']", timeout=20000)
        _sign_in(pg, "op1")
        assert _data(pg, "next") == "op1-training-001"
    finally:
        pg.close()
        srv.stop()
