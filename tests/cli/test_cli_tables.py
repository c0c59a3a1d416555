"""Tables: nothing is cut in a pipe; on a narrow terminal a cut is marked and ``--wide`` shows it all."""

from __future__ import annotations

import re

import pytest

from vaplan.cli import main

LONG = "A very long description of the first subtask that goes on and on beyond forty characters"
TASK = f"""format: vaplan/1
name: Long
units: s
start: a
subtasks:
  P1: {LONG}
  P2: short
nodes:
  a:
    subtask: P1
    autonomous: {{cost: 2, next: [{{to: b, p: 0.9}}], failure_cost: 15}}
    manual: {{cost: 6, next: [{{to: b, p: 0.99}}], failure_cost: 15}}
  b:
    subtask: P2
    autonomous: {{cost: 1, next: [{{to: G, p: 0.6}}], failure_cost: 15}}
    manual: {{cost: 5, next: [{{to: G, p: 0.97}}], failure_cost: 15}}
  G: {{goal: true}}
"""
ANSI = re.compile(r"\x1b\[[0-9;]*m")


@pytest.fixture
def long_task(tmp_path):
    path = tmp_path / "long.yaml"
    path.write_text(TASK)
    return str(path)


def _out(capsys, *argv) -> str:
    assert main(list(argv)) == 0
    return ANSI.sub("", capsys.readouterr().out)


def test_a_pipe_cuts_nothing(capsys, long_task):
    text = _out(capsys, "levels", long_task)
    assert f"P1 {LONG}" in text and "…" not in text
    assert all(line == line.rstrip() for line in text.splitlines())  # no padding to a terminal's width


def test_a_narrow_terminal_marks_the_cut_and_wide_shows_it(capsys, long_task, monkeypatch):
    monkeypatch.setenv("FORCE_COLOR", "1")  # rich: a terminal
    monkeypatch.setenv("COLUMNS", "70")
    text = _out(capsys, "levels", long_task)
    assert "P1 A very long description of the first…" in text and LONG not in text
    assert "--wide prints them in full" in " ".join(text.split())  # the terminal wraps the line
    wide = _out(capsys, "levels", long_task, "--wide")
    assert f"P1 {LONG}" in wide and "…" not in wide


def test_diagnostics_in_a_pipe_keeps_headers_and_lines_whole(capsys, examples_dir):
    text = _out(capsys, "diagnostics", str(examples_dir / "disinfection.yaml"))
    for header in ("delta-mu(M_j)", "operators", "mu ln(f_H) int delta-mu", "sum mu(M)/mu(P)"):
        assert header in text, header
    assert "…" not in text
    first = text.splitlines()[0]
    assert first.endswith("delta-mu from none (std)")  # the title line is not wrapped at 80 columns
