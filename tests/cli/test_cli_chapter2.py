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
from vaplan.cli import main  # noqa: E402
from vaplan.sim.phases import mean, variance  # noqa: E402
from vaplan.sim.picking.ch2_experiment import LEVELS, choose  # noqa: E402


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ch2")
    code = main(["experiment", "chapter2", "--operators", "1", "--trials", "1", "--scenarios", "single,cluttered",
                 "--out", str(out), "--seed", "4", "--quiet"])
    return code, out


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
    code, out = run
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


def test_text_output_has_the_three_tables(tmp_path):
    out = tmp_path / "o"
    p = subprocess.run([sys.executable, "-m", "vaplan", "experiment", "chapter2", "--operators", "1", "--trials", "1",
                        "--scenarios", "single", "--out", str(out), "--seed", "1"], capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr
    for head in ("Table 2.1", "Table 2.2", "Table 2.3", "VAP ranking"):
        assert head in p.stdout
    s = json.loads((out / "summary.json").read_text())
    row = next(line for line in p.stdout.splitlines() if line.startswith("Single") and "%" in line and "s " in line)
    assert str(s["scenarios"]["single"]["table_2_3"]["favoured_a_l"]) in row.split()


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
