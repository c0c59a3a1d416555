"""Fixtures of the study tests: a tiny protocol on the sampled cell (the toy pick task)."""

from __future__ import annotations

import pytest

from vaplan.cli import main
from vaplan.testing import TOY_TASKS


def init_study(tmp_path, *extra: str, operators: int = 2, name: str = "s"):
    """``vaplan study init`` of the toy pick task on the sampled cell; the directory."""
    task = tmp_path / "pick.yaml"
    task.write_text(TOY_TASKS["pick"])
    d = tmp_path / name
    code = main(["study", "init", str(d), "--task", str(task), "--cell", "sampled", "--operators", str(operators),
                 *extra])
    assert code == 0
    return d


@pytest.fixture
def make_study(tmp_path):
    """:func:`init_study` in this test's temporary directory."""
    return lambda *extra, **kw: init_study(tmp_path, *extra, **kw)


@pytest.fixture
def tiny(tmp_path, capsys):
    """A two-operator study: one training trial, one data round, two validation trials of levels 0 and 2."""
    d = init_study(tmp_path, "--training", "1", "--rounds", "1", "--validation-trials", "2", "--levels", "0,2")
    capsys.readouterr()
    return d
