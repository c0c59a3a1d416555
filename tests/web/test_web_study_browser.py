"""The Study page in a real browser (Debian's chromium via Playwright) on a short study: two
pseudonymous operators, a training trial, one data round, validation of two levels with a NASA-TLX
form after each; a scripted person answers the manual modules on the page. The server (``vaplan
serve --study``, a real process) is killed mid-validation and started again: the study resumes at
the same trial, nothing lost or duplicated (ledger and store rows counted)."""

from __future__ import annotations

import pytest

from support import require_module, wait_until
from support.study_page import Server, chromium, click, count_rows, data, drive, sign_in, toy_study

sync_api = require_module("playwright.sync_api")
require_module("uvicorn")
require_module("pyarrow")

pytestmark = [pytest.mark.timeout(300), pytest.mark.slow]


@pytest.fixture(scope="module")
def browser():
    with chromium("vaplan-study-chromium-") as ctx:
        yield ctx


def _click(pg, selector):
    click(pg, selector, sync_api.TimeoutError)


def _step(pg):
    """One action of the scripted person and experimenter; False when there is nothing to do."""
    if data(pg, "prompt"):
        _click(pg, "#manual-buttons button[data-success]")
    elif data(pg, "owed"):
        _click(pg, "#forms button[data-submit]")
    elif data(pg, "running"):
        pass
    elif data(pg, "next") and pg.is_enabled("#start-btn"):
        _click(pg, "#start-btn")
    else:
        return False
    pg.wait_for_timeout(350)
    return True


def _drive(pg, until, *, timeout=120):
    drive(pg, lambda: _step(pg), until, timeout=timeout)


def test_a_killed_server_resumes_the_study_with_nothing_lost_or_doubled(browser, tmp_path, capsys):
    d = toy_study(tmp_path, "--training", "1", "--rounds", "1", "--validation-trials", "1", "--levels", "0,1",
                  operators=2)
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
        sign_in(pg, "op1")
        _drive(pg, lambda: "waits for the data phase of op2" in pg.inner_text("#wait"))
        sign_in(pg, "op2")
        _drive(pg, lambda: data(pg, "next").startswith("op2-validation"))
        sign_in(pg, "op1")
        pg.wait_for_selector("#fit-table")  # the fit's levels, shown before validation starts
        assert "level 0" in pg.inner_text("#fit-table") and "level 1" in pg.inner_text("#fit-table")
        killed = data(pg, "next")
        assert killed.startswith("op1-validation")
        _click(pg, "#start-btn")
        wait_until(lambda: data(pg, "prompt"), timeout=20, what="the validation trial's manual module")
        srv.kill()  # mid-validation, a manual module up
        srv.stop()
        srv = Server(d)
        pg.goto(srv.url)
        pg.wait_for_selector("body[data-ready='1']", timeout=20000)
        sign_in(pg, "op1")
        assert data(pg, "next") == killed  # the next unrun trial: the one cut short
        _drive(pg, lambda: data(pg, "next") == "" and not data(pg, "owed") and not data(pg, "running"))
        sign_in(pg, "op2")
        _drive(pg, lambda: data(pg, "complete") == "1" and not data(pg, "owed"))
        assert not errors, errors
    finally:
        pg.close()
        srv.stop()

    _, answers, _ = count_rows(d, killed)  # every planned trial done once; the cut-short one never
    tlx = [a for a in answers if a["form"] == "nasa-tlx" and a["item"] == "raw_tlx"]
    assert len(tlx) == 4 and all(a["value"] == 50.0 for a in tlx)


def test_with_a_token_the_token_page_opens_the_study_page(browser, tmp_path, capsys):
    d = toy_study(tmp_path)
    capsys.readouterr()
    srv = Server(d, "--token", "a-study-token-0123")
    pg = browser.new_page()
    try:
        pg.goto(srv.url)
        pg.fill("#tok", "a-study-token-0123")
        pg.click("button[type=submit]")
        pg.wait_for_selector("body[data-ready='1']", timeout=20000)
        sign_in(pg, "op1")
        assert data(pg, "next") == "op1-training-001"
    finally:
        pg.close()
        srv.stop()
