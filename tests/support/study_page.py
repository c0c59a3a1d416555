"""The Study page (``vaplan serve --study DIR``) in a Playwright page, as the study's browser tests
drive it: the server in its own process (killed with SIGKILL: a crash), sign-in, and a scripted
person and experimenter stepping through the protocol."""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable

from support import wait_until

__all__ = ["Server", "data", "idle", "sign_in", "click", "drive", "chromium", "toy_study", "server_env", "count_rows", "SRC"]

SRC = os.path.join(os.path.dirname(__file__), "..", "..", "src")
CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking"]


@contextlib.contextmanager
def chromium(prefix: str):
    """A headless Debian chromium (Playwright persistent context) in a fresh profile."""
    from support import require, require_module

    require(os.path.exists(CHROMIUM), CHROMIUM)
    sync_api = require_module("playwright.sync_api")
    profile = tempfile.mkdtemp(prefix=prefix)
    try:
        with sync_api.sync_playwright() as p:
            ctx = p.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, args=ARGS, headless=True)
            try:
                yield ctx
            finally:
                ctx.close()
    finally:
        shutil.rmtree(profile, ignore_errors=True)


def toy_study(tmp_path, *extra: str, operators: int = 1):
    """``vaplan study init`` of the toy pick task on the sampled cell in ``tmp_path/study``; the directory."""
    from vaplan.cli import main
    from vaplan.testing import TOY_TASKS

    task = tmp_path / "pick.yaml"
    task.write_text(TOY_TASKS["pick"])
    d = tmp_path / "study"
    assert main(["study", "init", str(d), "--task", str(task), "--cell", "sampled", "--operators", str(operators),
                 *extra]) == 0
    return d


def server_env() -> dict[str, str]:
    """The environment of a ``vaplan`` subprocess that runs this checkout's source."""
    return dict(os.environ, PYTHONPATH=os.path.abspath(SRC) + os.pathsep + os.environ.get("PYTHONPATH", ""))


class Server:
    """``vaplan serve --study DIR`` in its own process (killed with SIGKILL: a crash)."""

    def __init__(self, d, *extra, timeout: float = 60, env: dict | None = None):
        self.proc = subprocess.Popen([sys.executable, "-m", "vaplan", "serve", "--study", str(d), "--port", "0", *extra],
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     env=env or server_env())
        line = ""
        deadline = time.monotonic() + timeout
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


def data(pg, key):
    """The page's ``document.body.dataset[key]`` ('' when unset)."""
    return pg.evaluate(f"() => document.body.dataset.{key} || ''")


def idle(pg):
    """No trial runs."""
    return not data(pg, "running")


def sign_in(pg, op):
    """Sign ``op`` in with the consent box ticked, once no trial runs."""
    wait_until(lambda: idle(pg), timeout=60, what="the running trial to end")
    pg.select_option("#operator", op)
    pg.check("#consent")

    def signed():
        if data(pg, "operator") == op:
            return True
        pg.click("#signin-btn")
        pg.wait_for_timeout(300)
        return data(pg, "operator") == op

    wait_until(signed, timeout=30, what=f"{op} signed in")


def click(pg, selector, timeout_error):
    """Click ``selector``; a click the page re-rendered under is left to the next step."""
    try:
        pg.click(selector, timeout=3000)
    except timeout_error:
        pass


def drive(pg, step: Callable[[], bool], until: Callable[[], bool], *, timeout: float = 120):
    """Call ``step()`` (one action; False: nothing to do) until no trial runs and ``until()``."""
    deadline = time.monotonic() + timeout
    while not (idle(pg) and until()):
        assert time.monotonic() < deadline, "the session did not get there"
        if not step():
            pg.wait_for_timeout(200)


def count_rows(d, cut: str):
    """After a finished study in ``d`` whose trial ``cut`` was cut short once: check that every
    planned trial is done exactly once in the ledger and once in the store, the cut-short attempt in
    neither count; the done attempts, the answers and the store's events."""
    from vaplan.data import open_store
    from vaplan.study import open_study

    with open_study(d) as st:
        status = st.status()
        assert status["complete"]
        planned = sum(o["trials_planned"] for o in status["operators"])
        atts = st.attempts()
        done = [a for a in atts if a["state"] == "done"]
        assert len(done) == planned and len({a["trial_id"] for a in done}) == planned
        assert [a["trial_id"] for a in atts if a["state"] == "interrupted"] == [cut]
        answers = st.answers()
    with open_store(os.path.join(d, "trials.db"), create=False) as s:
        ev = s.events()
    assert set(ev.column("trial_id").to_pylist()) == {a["run_id"] for a in done}
    return done, answers, ev
