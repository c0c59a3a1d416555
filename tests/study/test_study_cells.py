"""The pilot on a MuJoCo cell (the picking cell): the cell's simulated operators stand for the protocol's own ids
(here not op1..opN), their trials land in the study's store under those ids, and the pilot stops
and resumes (``--limit``)."""

from __future__ import annotations

import pytest
import yaml

from support import require_module
from vaplan.cli import main
from vaplan.data import open_store
from vaplan.study import open_study

require_module("mujoco")
require_module("pyarrow")

pytestmark = [pytest.mark.timeout(300), pytest.mark.slow]


def test_a_cell_pilot_runs_under_the_protocols_ids(tmp_path, capsys):
    d = tmp_path / "s"
    assert main(["study", "init", str(d), "--task", "bin_picking_uncluttered", "--cell", "uncluttered", "--operators",
                 "2", "--rounds", "1"]) == 0
    doc = yaml.safe_load((d / "study.yaml").read_text())
    doc["operators"] = ["p-ana", "p-ben"]
    (d / "study.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    assert main(["study", "pilot", str(d), "--limit", "1", "--quiet"]) == 0
    assert main(["study", "pilot", str(d), "--limit", "1", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "1 trials run, 1 done before" in out
    with open_study(d) as st:
        done = st.done()
        assert sorted(done) == ["p-ana-training-001", "p-ben-training-001"]
    with open_store(d / "trials.db", create=False) as s:
        ev = s.events().to_pylist()
    assert {e["trial_id"] for e in ev} == set(done)
    assert {e["operator"] for e in ev} == {"p-ana", "p-ben"} and {e["condition"] for e in ev} == {doc["condition"]}
