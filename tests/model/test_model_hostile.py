"""Task files a hostile or careless hand wrote: numbers past the float range in every spelling, text
that is not Unicode, several broken places at once, misspelt names in another case, YAML syntax
errors, YAML too big to parse in time, control characters in names. Each is one line per problem on
stderr, exit 2, never a traceback (the inputs are generated here)."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

import vaplan
from vaplan.cli import main
from vaplan.errors import MAX_SHOWN, TaskFormatError

GOOD = """\
name: t
start: S
subtasks: {A: first, B: second}
nodes:
  S: {fixed: {next: [{to: a, p: 1}]}}
  a:
    subtask: A
    autonomous: {cost: 2, next: [{to: b, p: 0.9}], failure_cost: 10, failure_to: S}
    manual: {cost: 5, next: [{to: b, p: 1}]}
  b:
    subtask: B
    autonomous: {cost: 1, next: [{to: G, p: 0.5}], failure_cost: 3}
    manual: {cost: 3, next: [{to: G, p: 1}]}
  G: {goal: true}
"""


def _check(tmp_path, capsys, text: str, name: str = "t.yaml") -> tuple[int, list[str]]:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8", errors="surrogatepass")
    code = main(["check", str(p)])
    return code, capsys.readouterr().err.strip().splitlines()


def _as_json(text: str) -> dict:
    from vaplan.model._read import parse_yaml
    from vaplan.model._validate import _plain

    return _plain(parse_yaml(text, "t.yaml"))


@pytest.mark.parametrize("literal", [
    "9" * 400, "-" + "9" * 400, "9" * 5000, "1_" * 2000 + "1", "0x" + "f" * 400, "0o" + "7" * 500,
    "0b" + "1" * 1100, "1e400", "-1e999", "0x" + "F" * 5000,
])
def test_yaml_numbers_past_the_float_range_are_not_finite(tmp_path, capsys, literal):
    code, err = _check(tmp_path, capsys, GOOD.replace("cost: 5,", f"cost: {literal},"))
    assert code == 2 and len(err) == 1, err
    assert "t.yaml: nodes.a.manual.cost: must be a finite number, got " in err[0]
    assert len(err[0]) < 200  # the literal is echoed cut


@pytest.mark.parametrize("literal", ["9" * 400, "-" + "9" * 400, "9" * 5000, "1e400"])
def test_json_numbers_past_the_float_range_are_not_finite(tmp_path, capsys, literal):
    text = json.dumps(_as_json(GOOD)).replace('"cost": 5', f'"cost": {literal}')
    code, err = _check(tmp_path, capsys, text, "t.json")
    assert code == 2 and len(err) == 1, err
    assert "t.json: nodes.a.manual.cost: must be a finite number, got " in err[0] and len(err[0]) < 200


def test_big_integers_in_range_and_odd_spellings_still_load(tmp_path):
    for literal, value in (("0x10", 16), ("0o17", 15), ("0b101", 5), ("1_000", 1000), ("0" * 500 + "7", 7)):
        task = vaplan.loads_task(GOOD.replace("cost: 5,", f"cost: {literal},"), warn=False)
        assert task.nodes["a"].modes["manual"].cost == value
    # spellings ruamel takes for numbers that are not numbers are text (a string where a number goes)
    for literal in ("_", "._", "2024-01-01"):
        with pytest.raises(TaskFormatError, match=r"nodes\.a\.manual\.cost: must be a number, got a string"):
            vaplan.loads_task(GOOD.replace("cost: 5,", f"cost: {literal},"), warn=False)
    assert vaplan.loads_task(GOOD.replace("name: t", "name: 2024-01-01"), warn=False).name == "2024-01-01"


@pytest.mark.parametrize("fmt", ["yaml", "json"])
@pytest.mark.parametrize("where", ["name", "description", "key"])
def test_lone_surrogates_are_refused_at_load(tmp_path, capsys, fmt, where):
    if fmt == "yaml":
        text = {"name": GOOD.replace("name: t", 'name: "t\\ud800"'),
                "description": GOOD.replace("A: first", 'A: "fi\\udfffrst"'),
                "key": GOOD.replace("  G: {goal: true}", '  G: {goal: true, "x-\\udc80": 1}')}[where]
    else:
        doc = json.dumps(_as_json(GOOD))
        text = {"name": doc.replace('"name": "t"', '"name": "t\\ud800"'),
                "description": doc.replace('"A": "first"', '"A": "fi\\uDFFFrst"'),
                "key": doc.replace('"goal": true', '"goal": true, "x-\\udc80": 1')}[where]
    code, err = _check(tmp_path, capsys, text, f"t.{fmt}")
    assert code == 2 and len(err) == 1, err
    assert "not valid Unicode text (a lone surrogate" in err[0]
    assert ("line" in err[0]) if fmt == "yaml" else ({"name": "name:", "description": "subtasks.A:",
                                                     "key": "nodes.G.x-\\udc80:"}[where] in err[0])
    # a surrogate pair is one character, and fine
    ok = GOOD.replace("name: t", 'name: "t\\ud83d\\ude00"')
    assert vaplan.loads_task(ok, warn=False).name == "t\U0001f600"


def test_every_problem_of_a_file_is_reported(tmp_path, capsys):
    text = (GOOD.replace("subtask: A", "subtask: a")              # unknown subtask (case)
            .replace("cost: 2,", "cost: -2,")                     # negative cost
            .replace("p: 0.9", "p: 1.9")                          # p out of range
            .replace("manual: {cost: 5", "manual: {cots: 5")      # unknown key
            .replace("to: G, p: 1", "to: GG, p: 1"))              # unknown node
    code, err = _check(tmp_path, capsys, text)
    assert code == 2
    assert err == [
        f"vaplan: error: {tmp_path / 't.yaml'}: nodes.a.subtask: unknown subtask 'a'; did you mean 'A'?",
        f"vaplan: error: {tmp_path / 't.yaml'}: nodes.a.autonomous.cost: must be >= 0, got -2",
        f"vaplan: error: {tmp_path / 't.yaml'}: nodes.a.autonomous.next[0].p: must be in (0, 1], got 1.9",
        f"vaplan: error: {tmp_path / 't.yaml'}: nodes.a.manual.cots: unknown key; did you mean 'cost'?",
        f"vaplan: error: {tmp_path / 't.yaml'}: nodes.b.manual.next[0].to: unknown node 'GG'; did you mean 'G'?",
        f"vaplan: error: {tmp_path / 't.yaml'}: 5 problems",
    ]
    with pytest.raises(TaskFormatError) as info:
        vaplan.loads_task(text, source="t.yaml")
    exc = info.value
    assert exc.count == 5 and len(exc.problems) == 5 and exc.place == "nodes.a.subtask"
    assert str(exc) == "t.yaml: nodes.a.subtask: unknown subtask 'a'; did you mean 'A'? (and 4 more problems)"


def test_many_problems_are_cut_to_a_limit_then_counted(tmp_path, capsys):
    lines = GOOD.splitlines()
    bad = [f"  x{i}: {{fixed: {{cost: -{i + 1}, next: [{{to: G, p: 2}}]}}}}" for i in range(30)]
    code, err = _check(tmp_path, capsys, "\n".join(lines + bad) + "\n")
    assert code == 2 and len(err) == MAX_SHOWN + 1
    assert err[-1] == f"vaplan: error: {tmp_path / 't.yaml'}: 60 problems (the first {MAX_SHOWN} shown)"
    assert err[0].endswith("nodes.x0.fixed.cost: must be >= 0, got -1")
    assert err[1].endswith("nodes.x0.fixed.next[0].p: must be in (0, 1], got 2")


def test_a_single_problem_stays_one_line(tmp_path, capsys):
    code, err = _check(tmp_path, capsys, GOOD.replace("p: 0.9", "p: 1.2"))
    assert code == 2 and err == [f"vaplan: error: {tmp_path / 't.yaml'}: nodes.a.autonomous.next[0].p: "
                                 "must be in (0, 1], got 1.2"]


@pytest.mark.parametrize("edit,place,hint", [
    (("failure_to: S", "failure_to: s"), "nodes.a.autonomous.failure_to", "unknown node 's'; did you mean 'S'?"),
    (("start: S", "start: s"), "start", "'s' is not a node; did you mean 'S'?"),
    (("subtask: B", "subtask: b"), "nodes.b.subtask", "unknown subtask 'b'; did you mean 'B'?"),
    (("manual: {cost: 5", "Manual: {cost: 5"), "nodes.a.Manual", "unknown key; did you mean 'manual'?"),
    (("{to: G, p: 0.5}", "{to: g, p: 0.5}"), "nodes.b.autonomous.next[0].to", "unknown node 'g'; did you mean 'G'?"),
])
def test_suggestions_ignore_case(tmp_path, capsys, edit, place, hint):
    code, err = _check(tmp_path, capsys, GOOD.replace(*edit))
    assert code == 2 and len(err) == 1 and f"{place}: {hint}" in err[0], err


def test_start_named_in_another_case_is_suggested():
    text = GOOD.replace("start: S", "start: Start").replace("S:", "start:").replace("failure_to: S", "failure_to: start")
    with pytest.raises(TaskFormatError, match=r"start: 'Start' is not a node; did you mean 'start'\?"):
        vaplan.loads_task(text, warn=False)


@pytest.mark.parametrize("edit,line,fragment", [
    (("subtasks: {A: first, B: second}", "subtasks: {A: first, B: second"), 3, "flow mapping"),
    (("next: [{to: b, p: 0.9}]", "next: [{to: b, p: 0.9}"), 8, "flow sequence"),
    (("name: t", 'name: "t'), 1, "quoted scalar"),
    (("start: S", "start S\nfoo"), 2, "could not find expected ':'"),
    (("    manual: {cost: 5", "   manual: {cost: 5"), 9, "invalid YAML"),
    (("  G: {goal: true}", "  - G"), 14, "invalid YAML"),
])
def test_yaml_syntax_errors_name_the_line_of_the_mistake(tmp_path, capsys, edit, line, fragment):
    code, err = _check(tmp_path, capsys, GOOD.replace(*edit))
    assert code == 2 and len(err) == 1, err
    assert f"t.yaml: line {line}: invalid YAML" in err[0] and fragment in err[0], err


def test_yaml_parse_work_is_capped(tmp_path, capsys, monkeypatch):
    from vaplan.model import _read

    text = GOOD + "".join(f"  n{i}: {{goal: true}}\n" for i in range(200))
    assert vaplan.loads_task(text, warn=False)
    monkeypatch.setattr(_read, "MAX_YAML_EVENTS", 500)
    code, err = _check(tmp_path, capsys, text)
    assert code == 2 and len(err) == 1 and "more than 500 YAML events" in err[0] and "JSON" in err[0], err
    monkeypatch.undo()
    # a deadline stops the parse itself, at the line it had reached
    big = GOOD + "".join(f"  n{i}: {{goal: true, x-a: [1, 2, 3]}}\n" for i in range(3000))
    with pytest.raises(TaskFormatError, match="deadline") as info:
        _read.parse_text(big, source="big.yaml", fmt="yaml", deadline=time.monotonic() + 0.05)
    assert int(info.value.place.split()[1]) < big.count("\n") / 2


@pytest.mark.filterwarnings("default::vaplan.errors.VaplanWarning")
def test_control_characters_never_reach_the_terminal(tmp_path, capsys):
    bad = tmp_path / "a\nb\x1b[2J.yaml"
    bad.write_text(GOOD.replace("p: 0.9", "p: 1.2"))
    r = subprocess.run([sys.executable, "-m", "vaplan", "check", str(bad)], capture_output=True, text=True)
    assert r.returncode == 2 and "\x1b" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert "a\\nb\\x1b[2J.yaml: nodes.a.autonomous.next[0].p" in r.stderr
    evil = tmp_path / "evil\x1b[2J.yaml"
    evil.write_text(GOOD.replace("name: t", 'name: "\\e[2J\\e[31mowned"').replace("A: first", 'A: "fi\\u202erst\\n2"')
                    + '  "orphan\\e[1A": {goal: true}\n')
    for cmd in (["levels", str(evil)], ["check", str(evil)], ["cost", str(evil), "--autonomous", "A"],
                ["optimum", str(evil)], ["vap", str(evil)]):
        main(cmd)
        got = capsys.readouterr()
        out = got.out + got.err
        assert "owned" in out or "orphan" in out, (cmd, out)
        assert "\x1b" not in out and "\u202e" not in out, (cmd, out)
