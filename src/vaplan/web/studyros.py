"""A study's trials on a ROS 1 robot (``cell: ros1``): the Study page sends each slot to the robot's
executive node and books it when the trial is in the study's store.

The robot runs ``vaplan ros executive TASK --requests --store DIR/trials.db --manual operator``
(:meth:`vaplan.ros.executive_node.RosExecutive.serve`): the executive node, recording into the
study's own trial store. For each slot :class:`RosSlotRunner`

1. opens the slot's attempt in the ledger (its run id, as for a simulated trial);
2. stops a trial the robot still runs for an earlier, cut-short attempt (a console that died
   mid-trial leaves the robot running it; that attempt is already marked ``interrupted``);
3. sends the trial request on ``/vaplan/trial`` -- the plan's autonomous subtasks (a validation
   level's from the fit) and the trial's id, operator, condition, phase, index and level -- again
   every half second until the executive's ``request`` event for the run id comes back (the node
   drops repeats);
4. shows the executive's manual prompts (``/vaplan/state``) on the Study page and sends the
   person's answer on ``/vaplan/answer`` (a prompt counts once its state is newer than the
   execution event that ended the last answered one: state and events come on two topics); a stop goes out as ``stop`` on ``/vaplan/command``;
5. on the trial's ``trial-end`` event waits for its row in ``DIR/trials.db`` and marks the attempt
   ``done`` with the stored cost and result (``stopped``: ``interrupted``). A trial the study's store
   never gets (the executive records elsewhere) is an error, the attempt ``interrupted``.
"""

from __future__ import annotations

import json
import os
import sqlite3
import time
from typing import Any

from vaplan.errors import InputError

__all__ = ["RosSlotRunner", "stored_trial"]


def stored_trial(path: str, trial_id: str) -> dict | None:
    """The finished trial ``trial_id`` in the SQLite trial store ``path``: ``result``, ``cost``,
    ``n_events`` (None while it is missing or still running)."""
    if not os.path.exists(path):
        return None
    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=10)
    try:
        row = con.execute("select status, result, cost, n_events from runtime_trials where trial_id = ?",
                          (trial_id,)).fetchone()
    except sqlite3.OperationalError:  # no trial table yet
        return None
    finally:
        con.close()
    if row is None or row[0] == "running" or row[1] is None:
        return None
    return {"result": row[1], "cost": float(row[2] or 0.0), "n_events": int(row[3] or 0)}


class _Stopped(Exception):
    pass


class RosSlotRunner:
    """Runs a study's slots on the robot (see the module docstring).

    Parameters
    ----------
    study : Study
    link : vaplan.web.rosview.RosLink
        The console's ROS node.
    begin_timeout : float, default 30
        Seconds to wait for the executive to take a request.
    store_timeout : float, default 15
        Seconds to wait, after the trial's end, for its row in the study's store.
    """

    def __init__(self, study, link, *, begin_timeout: float = 30.0, store_timeout: float = 15.0) -> None:
        self.study = study
        self.link = link
        self.begin_timeout = begin_timeout
        self.store_timeout = store_timeout
        self._stop = False

    def stop(self) -> None:
        """Stop the running trial (the robot's executive gets ``stop``)."""
        self._stop = True

    def _events(self, after: int) -> tuple[int, list[dict]]:
        evs = self.link.recent(after)
        return (evs[-1]["seq"] if evs else after), evs

    def _free_robot(self, run_id: str) -> None:
        """Stop a trial the robot still runs for another attempt (one cut short)."""
        end = time.monotonic() + self.begin_timeout
        while not self.link.snapshot().get("connected"):  # its latched state tells what it runs
            if self._stop:
                raise _Stopped
            if time.monotonic() > end:
                raise InputError(f"no ROS executive publishes {self.link.ns}/state within {self.begin_timeout:g} s "
                                 f"(start vaplan ros executive TASK --requests --manual operator --store "
                                 f"{self.study.path('trials.db')})", place="ros1")
            time.sleep(0.05)
        s = self.link.snapshot()
        if not (s.get("connected") and s.get("status") in ("running", "holding") and s.get("trial_id") != run_id):
            return
        end = time.monotonic() + self.begin_timeout
        sent = 0.0
        while self.link.snapshot().get("status") in ("running", "holding"):
            if time.monotonic() > end:
                raise InputError(f"the robot still runs trial {s.get('trial_id')!r} and does not stop",
                                 place="ros1")
            if time.monotonic() - sent > 0.5 and self.link.listeners("command") > 0:  # until it is heard
                self.link.send("command", "stop")
                sent = time.monotonic()
            time.sleep(0.05)

    def _send(self, run_id: str, request: dict, after: int) -> int:
        """Send ``request`` until the executive's ``request`` event for ``run_id`` comes back."""
        text = json.dumps(request)
        end = time.monotonic() + self.begin_timeout
        sent = 0.0
        while True:
            if self._stop:
                raise _Stopped
            after, evs = self._events(after)
            for e in evs:
                if e["kind"] == "request-error":
                    raise InputError(f"the robot's executive refused the trial: {e['row'].get('error')}",
                                     place="ros1")
                if e["kind"] in ("request", "trial-begin") and e["row"].get("trial_id") == run_id:
                    return after
            if time.monotonic() > end:
                raise InputError(f"no ROS executive took the trial within {self.begin_timeout:g} s (start vaplan "
                                 f"ros executive TASK --requests --manual operator --store "
                                 f"{self.study.path('trials.db')})", place="ros1")
            if time.monotonic() - sent > 0.5 and self.link.listeners("trial") > 0:
                self.link.send("trial", text)
                sent = time.monotonic()
            time.sleep(0.05)

    def run(self, slot, desk) -> dict:
        """Run ``slot`` on the robot; the result as :func:`vaplan.study.run.run_slot` returns it.

        Parameters
        ----------
        slot : Slot
        desk : StudyDesk
            Where the manual prompts show and the person's answers come from.

        Returns
        -------
        dict
        """
        study = self.study
        _task, _spec, auto = study.trial_spec(slot)
        self._stop = False
        run_id = study.begin(slot, auto)
        t0 = time.perf_counter()
        request = {"trial_id": run_id, "operator": slot.operator, "condition": study.condition_of(slot),
                   "phase": slot.phase, "trial_index": slot.trial_index, "autonomous": list(auto),
                   "level": slot.level}
        try:
            self._free_robot(run_id)
            after, _ = self._events(0)
            after = self._send(run_id, request, after)
            end = self._follow(run_id, desk, after)
            stored = None
            deadline = time.monotonic() + self.store_timeout
            while stored is None and time.monotonic() < deadline:
                stored = stored_trial(study.path("trials.db"), run_id)
                if stored is None:
                    time.sleep(0.1)
            if stored is None:
                raise InputError(f"trial {run_id} ended on the robot ({end.get('result')}) but is not in the "
                                 f"study's store: the executive must record into {study.path('trials.db')}",
                                 place="ros1")
        except _Stopped:
            study.interrupt(run_id)
            return {"run_id": run_id, "cost": 0.0, "outcome": "stopped", "level": slot.level, "plan": list(auto),
                    "wall": time.perf_counter() - t0}
        except BaseException:
            study.interrupt(run_id)
            raise
        finally:
            desk.clear_prompt()
        outcome = "stopped" if stored["result"] == "stopped" else stored["result"]
        study.finish(run_id, cost=stored["cost"], outcome=outcome)
        return {"run_id": run_id, "cost": stored["cost"], "outcome": outcome, "level": slot.level,
                "plan": list(auto), "wall": time.perf_counter() - t0}

    def _follow(self, run_id: str, desk, after: int) -> dict[str, Any]:
        """Relay prompts and answers until the trial's ``trial-end`` event; its row."""
        # a prompt is shown only when the state saying so is newer than the execution that ended the
        # last answered one (state and events come on two topics: an old prompt may still show)
        fresh_after, answered, stop_sent = 0.0, False, 0.0
        while True:
            after, evs = self._events(after)
            for e in evs:
                if e["row"].get("trial_id") != run_id:
                    continue
                if e["kind"] == "execution" and answered:
                    fresh_after, answered = e["stamp"], False
                elif e["kind"] == "trial-end":
                    return e["row"]
            if self._stop and time.monotonic() - stop_sent > 0.5 and self.link.listeners("command") > 0:
                self.link.send("command", "stop")  # again until the trial ends (a message to a new link is lost)
                stop_sent = time.monotonic()
            s = self.link.snapshot()
            if (s.get("trial_id") == run_id and s.get("prompt") and not answered and not self._stop
                    and s.get("stamp", 0.0) > fresh_after):
                desk.show_prompt({"trial": run_id, "node": s.get("node"), "subtask": s.get("subtask") or None,
                                  "description": s.get("prompt"), "successors": list(s.get("successors") or ()),
                                  "since": time.time()})
            answer = desk.take_answer() if self.link.listeners("answer") > 0 else None
            if answer is not None:
                result, to = answer
                succ = list(s.get("successors") or ())
                if result == "success":
                    self.link.send("answer", f"ok {to if to in succ else succ[0]}" if succ else "ok")
                elif result == "failure":
                    self.link.send("answer", "fault the operator reported a failure")
                answered = True
                desk.clear_prompt()
            time.sleep(0.05)
