"""The terminal operator interface, driven for real: a subprocess's stdin pipe and a pty."""

from __future__ import annotations

import json
import os
import pty
import select
import subprocess
import sys
import textwrap
import time

CHAIN = """
name: toy chain
start: a
subtasks: {P1: find, P2: grasp}
nodes:
  a: {subtask: P1, autonomous: {cost: 2, next: [{to: b, p: 0.9}], failure_cost: 10},
      manual: {cost: 5, next: [{to: b, p: 0.6}, {to: c, p: 0.3}], failure_cost: 10}}
  b: {subtask: P2, autonomous: {cost: 3, next: [{to: g, p: 0.8}], failure_cost: 20},
      manual: {cost: 6, next: [{to: g, p: 0.9}], failure_cost: 20}}
  c: {fixed: {cost: 1, next: [{to: g, p: 1}]}}
  g: {goal: true}
"""

DRIVER = textwrap.dedent('''
    import json, sys, vaplan
    from vaplan.runtime import (Executive, FixedPlan, RecordingRobot, TerminalOperator, VapThreshold,
                                Adaptive, operator_module)
    task = vaplan.loads_task(sys.argv[1])
    op = TerminalOperator(ask_level=sys.argv[2] == "level")
    robot = RecordingRobot()
    if sys.argv[2] == "propose":
        pol = Adaptive(mixed_initiative=True, proposal_timeout=float(sys.argv[3]), on_timeout="decline",
                       estimator=lambda ex, node: {"nodes.b.autonomous.next[0].p": 0.05} if node == "b" else None)
    elif sys.argv[2] == "level":
        pol = VapThreshold(0)
    else:
        pol = FixedPlan([])
    ex = Executive(task, pol, operator=op, robot=robot)
    ex.register("P1", manual=operator_module, autonomous=lambda c: "b")
    ex.register("P2", manual=operator_module, autonomous=lambda c: "g")
    if "c" in task.nodes:
        ex.register("c", fixed=lambda c: "g")
    r = ex.run_trial()
    ev = [(e["node"], e["mode"], e["result"], e["next_node"], e["reason"]) for e in ex.recorder.events]
    print("RESULT " + json.dumps({"result": r.result, "status": r.status, "events": ev, "robot": robot.calls,
                                  "logs": [g["kind"] for g in ex.recorder.logs]}), flush=True)
''')


def _driver(tmp_path):
    p = tmp_path / "driver.py"
    p.write_text(DRIVER)
    return str(p)


def _result(out: str) -> dict:
    line = next(ln for ln in out.splitlines() if "RESULT " in ln)
    return json.loads(line.split("RESULT ", 1)[1])


def test_terminal_prompts_through_a_pipe(tmp_path):
    # P1: a retry, an unknown answer, then success to the 2nd successor (c); c is fixed -> goal
    answers = "retry\nwhat\nok 2\n"
    out = subprocess.run([sys.executable, _driver(tmp_path), CHAIN, "plain"], input=answers,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    res = _result(out.stdout)
    assert res["result"] == "success"
    assert [e[:4] for e in res["events"]] == [["a", "manual", "retry", None], ["a", "manual", "success", "c"],
                                              ["c", "fixed", "success", "g"]]
    assert "successors: 1=b, 2=c" in out.stdout and "not understood" in out.stdout


def test_terminal_fault_hold_and_stop(tmp_path):
    out = subprocess.run([sys.executable, _driver(tmp_path), CHAIN, "plain"], input="ok b\nfault slipped off\n",
                         capture_output=True, text=True, timeout=60)
    res = _result(out.stdout)
    assert res["result"] == "fault" and res["events"][-1][4] == "slipped off"
    out = subprocess.run([sys.executable, _driver(tmp_path), CHAIN, "plain"], input="hold\nresume\nok b\nstop\n",
                         capture_output=True, text=True, timeout=60)
    res = _result(out.stdout)
    assert res["status"] == "stopped"
    assert res["robot"] == ["hold", "resume", "hold"]  # hold, resume, then stop holds the robot first
    assert res["logs"] == ["hold", "resume", "stop"]
    # end of input counts as stop: the robot holds, nothing hangs
    out = subprocess.run([sys.executable, _driver(tmp_path), CHAIN, "plain"], input="", capture_output=True,
                         text=True, timeout=60)
    assert _result(out.stdout)["status"] == "stopped"


LINE = """
name: two-step chain
start: a
subtasks: {P1: find, P2: grasp}
nodes:
  a: {subtask: P1, autonomous: {cost: 2, next: [{to: b, p: 0.9}], failure_cost: 10},
      manual: {cost: 5, next: [{to: b, p: 0.95}], failure_cost: 10}}
  b: {subtask: P2, autonomous: {cost: 3, next: [{to: g, p: 0.8}], failure_cost: 20},
      manual: {cost: 6, next: [{to: g, p: 0.9}], failure_cost: 20}}
  g: {goal: true}
"""


def test_terminal_sets_a_l_between_subtasks(tmp_path):
    """Alg. 2.1 step 4 at a terminal: A_L 2 before P1 (autonomous), 0 before P2 (manual)."""
    out = subprocess.run([sys.executable, _driver(tmp_path), LINE, "level"], input="2\n9\n0\nok\n",
                         capture_output=True, text=True, timeout=60)
    res = _result(out.stdout)
    assert res["result"] == "success", out.stdout
    assert [e[1] for e in res["events"]] == ["autonomous", "manual"]
    assert res["logs"] == ["level", "level"]
    assert "A_L for P1 [0] (0-2, Enter keeps)" in out.stdout and "A_L must be an integer in [0, 2]" in out.stdout


def _pty_run(tmp_path, args, script):
    """Run the driver on a pty; ``script`` is a list of (prompt substring to wait for, text to send)."""
    master, slave = pty.openpty()
    proc = subprocess.Popen([sys.executable, _driver(tmp_path), CHAIN, *args], stdin=slave, stdout=slave,
                            stderr=slave, close_fds=True)
    os.close(slave)
    buf = b""
    t_end = time.monotonic() + 60
    steps = list(script)
    try:
        while time.monotonic() < t_end:
            r, _, _ = select.select([master], [], [], 0.1)
            if r:
                try:
                    chunk = os.read(master, 4096)
                except OSError:
                    break
                if not chunk:
                    break
                buf += chunk
            while steps and steps[0][0].encode() in buf:
                want, send = steps.pop(0)
                buf_marker = buf.rindex(want.encode()) + len(want)
                buf = buf[:buf_marker] + b"\x00" + buf[buf_marker:]  # do not match the same prompt twice
                if send is not None:
                    os.write(master, send.encode())
            if b"RESULT " in buf and buf.rstrip().endswith(b"}"):
                break
        proc.wait(30)
    finally:
        proc.kill()
        os.close(master)
    text = buf.replace(b"\x00", b"").decode(errors="replace")
    return proc.returncode, text


def test_pty_proposal_times_out_and_is_declined(tmp_path):
    code, text = _pty_run(tmp_path, ["propose", "0.5"], [("proposes", None)])  # nobody answers
    assert code == 0, text
    res = _result(text.replace("\r\n", "\n"))
    assert "approve? [y/n] (0.5 s)" in text
    assert [e[1] for e in res["events"]] == ["autonomous", "autonomous"]  # declined: P2 stays autonomous
    assert "proposal" in res["logs"]


def test_pty_proposal_approved(tmp_path):
    code, text = _pty_run(tmp_path, ["propose", "20"], [("approve?", "y\n"), ("report", "ok\n")])
    res = _result(text.replace("\r\n", "\n"))
    assert res["result"] == "success"
    assert [e[1] for e in res["events"]] == ["autonomous", "manual"]  # approved: P2 handed to the operator
