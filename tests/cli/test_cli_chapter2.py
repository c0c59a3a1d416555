"""``vaplan experiment chapter2`` end to end (tiny: one operator, one trial, two scenarios), checked
against its own trial store."""

from __future__ import annotations

import json
import subprocess
import sys
from collections import defaultdict

import pytest

from support import require_module

require_module("mujoco")
require_module("cv2")
require_module("pyarrow")

import vaplan  # noqa: E402
from vaplan.sim.phases import mean, variance  # noqa: E402
from vaplan.sim.picking.ch2_experiment import LEVELS, choose, run_chapter2  # noqa: E402
from vaplan.sim.picking.ch2_report import chapter2_tables  # noqa: E402


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ch2")
    seen = []
    res = run_chapter2(operators=1, trials=1, scenarios=("cluttered", "single"), out=out, seed=4, workers=2,
                       progress=lambda label, done, total: seen.append((label, done, total)))
    return 0, out, res, seen


def test_progress_counts_every_trial_once(run):
    _code, _out, _res, seen = run
    assert {t for _, _, t in seen} == {14}
    done = [d for _, d, _ in seen]
    assert done == sorted(done) and done[-1] == 14
    # the single scenario runs first (the thesis' order), then the cluttered one
    labels = [lb for lb, _, _ in seen]
    assert labels[0].startswith("single: A_L 1") and labels[-1].startswith("cluttered: chosen A_L")


def _trials(out):
    store = vaplan.data.open_store(str(out / "trials.db"))
    rows = store.events().to_pylist()
    store.close()
    by = defaultdict(list)
    for r in rows:
        by[r["trial_id"]].append(r)
    for rs in by.values():
        rs.sort(key=lambda r: r["start"])
    return by


def test_tables_agree_with_the_trial_store(run):
    code, out, _res, _seen = run
    assert code == 0
    s = json.loads((out / "summary.json").read_text())
    assert list(s["scenarios"]) == ["single", "cluttered"]
    by = _trials(out)
    assert len(by) == 2 * 7
    for sc, got in s["scenarios"].items():
        stats = {}
        for a_l in range(1, 7):
            rs = [by[t] for t in by if t.startswith(f"ch2-{sc}-L{a_l}-")]
            assert len(rs) == 1
            # the level's plan: the modes the trial ran
            ran = {(r["subtask"], r["mode"]) for t in rs for r in t if r["subtask"]}
            assert all((m == "autonomous") == (sub in LEVELS[a_l]) for sub, m in ran)
            # a trial ends at its first fault: no event after a fault, no return home
            for t in rs:
                faults = [i for i, r in enumerate(t) if r["result"] == "fault"]
                assert faults in ([], [len(t) - 1]) and all(r["node"] != "home" for r in t)
            times = [sum(r["end"] - r["start"] for r in t) for t in rs]
            failed = [float(t[-1]["result"] != "success" or t[-1]["next_node"] != "G") for t in rs]
            cell = got["table_2_1"][str(a_l)]
            assert cell["n"] == 1
            assert cell["time"] == pytest.approx(mean(times), rel=1e-6)
            assert cell["variance"] == pytest.approx(variance(times))
            assert got["table_2_2"][str(a_l)] == mean(failed)
            stats[a_l] = (mean(failed), mean(times))
        assert got["fixed_optimum"] == choose(stats)
        # the operator chose the chosen-level trial's A_L by the rule over their fixed-mode trials
        (vap_trial,) = [by[t] for t in by if t.startswith(f"ch2-{sc}-vap-")]
        t23 = got["table_2_3"]
        assert t23["n"] == 1 and t23["favoured_a_l"] == choose(stats)
        ran = {(r["subtask"], r["mode"]) for r in vap_trial if r["subtask"]}
        assert all((m == "autonomous") == (sub in LEVELS[t23["favoured_a_l"]]) for sub, m in ran)
        assert t23["time_per_item"] == pytest.approx(sum(r["end"] - r["start"] for r in vap_trial), rel=1e-6)
        for rule in ("local", "thesis"):
            v = got["vap"][rule]
            assert sorted(v["ranking"]) == ["P1", "P2", "P3"] and 1 <= v["choice"] <= 6
            assert v["rungs"][0]["a_l"] == 1 and v["rungs"][-1]["a_l"] == 6
    assert (out / "chapter2.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_tables_in_the_thesis_layout(run):
    _code, _out, res, _seen = run
    text = chapter2_tables(res.summary)
    lines = text.splitlines()
    for head in ("Table 2.1", "Table 2.2", "Table 2.3", "VAP ranking"):
        assert sum(line.startswith(head) for line in lines) == 1
    s = res.summary["scenarios"]
    i = lines.index(next(line for line in lines if line.startswith("Table 2.3")))
    row = lines[i + 2].split()
    t23 = s["single"]["table_2_3"]
    assert row[0] == "Single" and row[3:7] == [str(t23["favoured_a_l"]), str(s["single"]["fixed_optimum"]),
                                               str(s["single"]["vap"]["local"]["choice"]),
                                               str(s["single"]["vap"]["thesis"]["choice"])]
    assert lines[i + 3].split()[:4] == ["thesis", "0%", "50s", "3"]
    i = lines.index(next(line for line in lines if line.startswith("Table 2.2")))
    assert lines[i + 2].split() == ["Single"] + [f"{100 * s['single']['table_2_2'][str(a)]:.0f}%" for a in range(1, 7)]
    assert lines[i + 3].split() == ["thesis", "10%", "5%", "0%", "5%", "0%", "0%"]


def test_json_output_is_the_summary(tmp_path):
    out = tmp_path / "o"
    p = subprocess.run([sys.executable, "-m", "vaplan", "experiment", "chapter2", "--operators", "1", "--trials", "1",
                        "--scenarios", "multi", "--out", str(out), "--seed", "1", "--json"], capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    got = json.loads(p.stdout)
    assert got == json.loads((out / "summary.json").read_text())
    assert list(got["scenarios"]) == ["multi"] and got["scenarios"]["multi"]["table_2_3"]["n"] == 1


@pytest.mark.parametrize("argv, place", [
    (["--operators", "0"], "--operators: operators must be an integer >= 1, got 0"),
    (["--trials", "0"], "--trials: trials must be an integer >= 1, got 0"),
    (["--workers", "0"], "--workers"),
    (["--scenarios", "single,messy"], "--scenarios: unknown scenario 'messy'"),
    (["--scenarios", ","], "--scenarios: no scenario given"),
])
def test_bad_input_is_one_line_exit_2(tmp_path, argv, place):
    p = subprocess.run([sys.executable, "-m", "vaplan", "experiment", "chapter2", *argv, "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and place in lines[0] and "Traceback" not in p.stderr
