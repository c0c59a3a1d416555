"""The documented example (examples/runtime_toy.py) runs and records one trial per policy."""

from __future__ import annotations

import pathlib
import subprocess
import sys

from vaplan.runtime import SQLiteRecorder

ROOT = pathlib.Path(__file__).resolve().parents[2]


def test_runtime_toy_example(tmp_path):
    db = tmp_path / "toy.db"
    out = subprocess.run([sys.executable, str(ROOT / "examples" / "runtime_toy.py"), str(db)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "('proposal', 'approved')" in out.stdout
    with SQLiteRecorder(db) as rec:
        trials = rec.trials()
        assert [t["policy"] for t in trials] == ["fixed", "vap", "vap+", "adaptive"]
        assert all(t["status"] == "finished" for t in trials)
        assert sum(len(rec.events(t["trial_id"])) for t in trials) == sum(t["n_events"] for t in trials)
        # the printed summary and the stored trial rows agree on the level and plan each trial ended
        # under (the VAP run lowers A_L mid-trial; the adaptive run switches GRASP on)
        summary = [ln for ln in out.stdout.splitlines() if " -> " in ln and "cost" in ln]
        assert len(summary) == len(trials)
        for line, t in zip(summary, trials, strict=True):
            level, plan = line.split(", level ")[1].split(", plan ")
            assert level.strip() == str(t["level"]) and plan.strip() == (t["plan"] or "-"), (line, t)
        vap = next(t for t in trials if t["policy"] == "vap")
        assert vap["level"] == 1 and {e["level"] for e in rec.events(vap["trial_id"])} == {1, 3}
