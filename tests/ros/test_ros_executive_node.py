"""The executive as a ROS 1 node, end to end with real processes: the modules of
examples/pick_and_place_vap.yaml are actionlib servers in another process (the worked example),
the run is recorded into the trial store and, through ``rosbag record`` of ``/vaplan/events``,
imported again with ``vaplan trials import``; an operator process answers over the topics."""

from __future__ import annotations

import json
import os
import subprocess
import threading

import pytest
from ros_helpers import HERE, PY, TASK, VAPLAN, stop

from support import wait_until

pytestmark = pytest.mark.slow


def _subscribers(master, topic: str) -> list[str]:
    import xmlrpc.client

    with xmlrpc.client.ServerProxy(master.uri) as proxy:
        code, _msg, state = proxy.getSystemState("/test")
    return next((nodes for t, nodes in state[1] if t == topic), []) if code == 1 else []


def test_pick_and_place_with_action_servers_recorded_and_bag_imported(module_server, ros_env, rosmaster, tmp_path):
    from vaplan.data import open_store

    bag = tmp_path / "events.bag"
    rec = subprocess.Popen(["rosbag", "record", "-q", "-O", str(bag), "/vaplan/events"], env=ros_env,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    # a second subscriber beside the bag: its printed trial-end of the last trial proves that every
    # event has been delivered to the topic's subscribers
    listener = subprocess.Popen([PY, str(HERE / "events_listen.py")], env=ros_env, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
    heard: list[list[str]] = []

    def hear() -> None:
        for line in listener.stdout:
            heard.append(json.loads(line))

    threading.Thread(target=hear, daemon=True).start()
    try:
        wait_until(lambda: len(_subscribers(rosmaster, "/vaplan/events")) >= 2, what="rosbag record and the listener",
                   timeout=30)
        store = tmp_path / "trials.db"
        run = subprocess.run([*VAPLAN, "ros", "executive", str(TASK), "--optimal", "--trials", "4", "--store",
                              str(store), "--operator-id", "ana", "--condition", "ros", "--wait-subscribers", "5"],
                             env=ros_env, capture_output=True, text=True, timeout=180)
        assert run.returncode == 0, run.stderr
        trials = [json.loads(line) for line in run.stdout.splitlines()]
        assert len(trials) == 4 and all(t["policy"] == "vap+" and t["plan"] == ["ID", "XY"] for t in trials)
        wait_until(lambda: ["trial-end", trials[-1]["trial_id"]] in heard, timeout=30,
                   what="the last trial's end on /vaplan/events")
    finally:
        stop(listener, timeout=10)
        stop(rec, timeout=30)
    with open_store(str(store)) as st:
        tb = st.events().to_pylist()
    assert len(tb) == sum(t["n_events"] for t in trials)
    assert {(e["node"], e["mode"]) for e in tb} <= {("S", "fixed"), ("identify", "autonomous"),
                                                    ("position", "autonomous"), ("align", "manual"),
                                                    ("grasp", "fixed")}
    for t in trials:
        evs = [e for e in tb if e["trial_id"] == t["trial_id"]]
        assert all(e["operator"] == "ana" and e["condition"] == "ros" for e in evs)
        # the measured cost the servers reported (the file's module costs) is the trial's cost
        want = sum(e["end"] - e["start"] for e in evs) + (15.0 if t["result"] == "fault" else 0.0)
        assert t["cost"] == pytest.approx(want)
        if t["result"] == "success":
            assert [e["next_node"] for e in evs][-1] == "G"
    # the bag of /vaplan/events imports into a fresh store with the same rows
    imported = tmp_path / "imported.db"
    imp = subprocess.run([*VAPLAN, "trials", "import", str(bag), "--store", str(imported), "--json"],
                         env=ros_env, capture_output=True, text=True, timeout=120)
    assert imp.returncode == 0, imp.stderr
    with open_store(str(imported)) as st:
        back = st.events().to_pylist()
    key = ("trial_id", "node", "mode", "result", "next_node", "start", "end", "operator", "plan")
    assert sorted(tuple(e[k] for k in key) for e in back) == sorted(tuple(e[k] for k in key) for e in tb)


def test_operator_over_topics_sets_level_answers_and_holds(module_server, ros_env, tmp_path):
    driver = subprocess.Popen([PY, str(HERE / "operator_driver.py"), "2"], env=ros_env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert driver.stderr.readline().strip() == "ready"
        store = tmp_path / "trials.db"
        run = subprocess.run([*VAPLAN, "ros", "executive", str(TASK), "--vap", "0", "--manual", "operator",
                              "--store", str(store), "--wait-subscribers", "10"],
                             env=ros_env, capture_output=True, text=True, timeout=180)
        assert run.returncode == 0, run.stderr
        out, _ = driver.communicate(timeout=60)
    finally:
        if driver.poll() is None:
            driver.kill()
    assert driver.returncode == 0
    trial = json.loads(run.stdout.splitlines()[0])
    assert trial["policy"] == "vap" and trial["level"] == 2 and trial["result"] in ("success", "fault")
    states = [json.loads(line) for line in out.splitlines()]
    prompts = [s for s in states if s["prompt"]]
    assert prompts and all(s["mode"] == "manual" for s in prompts)
    assert any(s["status"] == "holding" for s in states) and states[-1]["status"] == "finished"
    from vaplan.data import open_store

    with open_store(str(store)) as st:
        modes = {e["subtask"]: e["mode"] for e in st.events().to_pylist() if e["subtask"]}
    # A_L = 2 from the operator: the two best-ranked subtasks autonomous, the third manual
    assert sorted(modes.values()).count("autonomous") == min(2, len(modes))


@pytest.mark.parametrize("argv, words", [
    (["ros", "executive", str(TASK), "--plan", "NOPE"], "unknown subtask 'NOPE'"),
    (["ros", "executive", str(TASK), "--level", "9"], "--level: level must be an integer in [0, 3], got 9"),
    (["ros", "executive", str(TASK)], "give one of --level, --optimal, --vap, --plan or --requests"),
    (["ros", "executive", str(TASK), "--requests", "--optimal"], "give one of --level"),
])
def test_executive_bad_input_is_one_line(argv, words, msgs_dir):
    r = subprocess.run([*VAPLAN, *argv], capture_output=True, text=True, timeout=60,
                       env={**os.environ, "PYTHONPATH": str(TASK.parents[1] / "src")})
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and words in r.stderr, r.stderr


def test_import_of_a_broken_bag_is_one_line(tmp_path):
    bad = tmp_path / "broken.bag"
    bad.write_bytes(b"#ROSBAG V2.0\nnot really a bag")
    r = subprocess.run([*VAPLAN, "trials", "import", str(bad), "--store", str(tmp_path / "t.db")],
                       capture_output=True, text=True, timeout=60,
                       env={**os.environ, "PYTHONPATH": str(TASK.parents[1] / "src")})
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "broken.bag" in r.stderr, r.stderr
    assert "cannot read ROS 1 bag" in r.stderr
