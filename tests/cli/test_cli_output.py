"""Output a script can rely on: bad output paths, non-regular inputs, atomic writers, tables that
keep every column, rich markup that never eats data, ``--json`` that carries what the text shows."""

from __future__ import annotations

import json
import os
import re
import stat
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vaplan._files import atomic_output, atomic_write
from vaplan.cli import main
from vaplan.errors import InputError


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def one_line_error(code, err, needle):
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vaplan: error: "), err
    assert needle in lines[0], lines[0]
    assert "Traceback" not in err


def no_temp_left(directory):
    assert not [p for p in os.listdir(directory) if ".tmp" in p], os.listdir(directory)


def chain_file(tmp_path, k: int) -> str:
    lines = ["format: vaplan/1", f"name: Chain {k}", "units: s", "start: n0", "subtasks:"]
    lines += [f"  P{i}: step {i}" for i in range(k)]
    lines += ["nodes:"]
    for i in range(k):
        nxt = f"n{i + 1}" if i < k - 1 else "G"
        lines.append(f"  n{i}:\n    subtask: P{i}\n"
                     f"    autonomous: {{cost: {1 + i % 3}, next: [{{to: {nxt}, p: {0.8 + 0.01 * i:.2f}}}], failure_cost: 20}}\n"
                     f"    manual: {{cost: {4 + i % 2}, next: [{{to: {nxt}, p: 0.99}}], failure_cost: 20}}")
    lines.append("  G: {goal: true}")
    path = tmp_path / f"chain{k}.yaml"
    path.write_text("\n".join(lines) + "\n")
    return str(path)


# -- output paths ------------------------------------------------------------------------------------
@pytest.mark.parametrize("make_bad, needle", [
    (lambda d: d / "missing" / "c.png", "does not exist"),
    (lambda d: d, "is a directory"),
    (lambda d: d / "c.txt", "unsupported extension"),
])
def test_plot_path_errors_are_one_line(capsys, tmp_path, examples_dir, make_bad, needle):
    bad = make_bad(tmp_path)
    code, _, err = run(capsys, "levels", examples_dir / "disinfection.yaml", "--plot", bad)
    one_line_error(code, err, needle)
    assert str(bad) in err
    no_temp_left(tmp_path)


def test_every_output_option_is_checked(capsys, tmp_path, examples_dir):
    task = examples_dir / "disinfection.yaml"
    store = tmp_path / "s.db"
    cases = [
        ("trials", "synth", task, "--trials", 2, "-o", tmp_path / "nope" / "t.csv"),
        ("trials", "synth", task, "--trials", 2, "-o", tmp_path / "t.txt"),
        ("trials", "export", "--store", store, "-o", tmp_path),
        ("fit", task, "--store", store, "-o", tmp_path / "fitted.txt"),
        ("fit", task, "--store", store, "-o", tmp_path / "gone" / "fitted.yaml"),
        ("report", task, "--out", tmp_path / "r.png"),
        ("export", task, "--to", "prism", "-o", tmp_path / "nodir" / "x.prism"),
        ("sensitivity", task, "--plot", tmp_path / "t.csv"),
    ]
    for argv in cases:
        code, _, err = run(capsys, *argv)
        assert code == 2 and len(err.strip().splitlines()) == 1, (argv, err)
        assert "Traceback" not in err
    assert not store.exists()  # refused before anything was opened
    no_temp_left(tmp_path)


# -- inputs that are not regular files ---------------------------------------------------------------
@pytest.fixture
def specials(tmp_path):
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    link = tmp_path / "zero.yaml"
    link.symlink_to("/dev/zero")
    link_fifo = tmp_path / "fifo-link.csv"
    link_fifo.symlink_to(fifo)
    return {"/dev/zero": "/dev/zero", "fifo": str(fifo), "link": str(link), "link_fifo": str(link_fifo)}


@pytest.mark.timeout(60)
def test_non_regular_inputs_are_refused(capsys, tmp_path, specials, examples_dir):
    for p in specials.values():
        code, _, err = run(capsys, "levels", p)
        one_line_error(code, err, "not a regular file")
        code, _, err = run(capsys, "trials", "import", p, "--store", tmp_path / "s.db", "--format", "csv")
        one_line_error(code, err, "not a regular file")
        code, _, err = run(capsys, "trials", "export", "--store", p, "-o", tmp_path / "x.csv")
        assert code == 2 and "Traceback" not in err, err
    cfg = tmp_path / "cfg"
    cfg.symlink_to("/dev/zero")
    from vaplan.rosfuse.config import load_config

    with pytest.raises(InputError, match="not a regular file"):
        load_config(cfg)


# -- atomic writers ----------------------------------------------------------------------------------
def test_atomic_writer_replaces_a_planted_symlink_never_its_target(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    out = tmp_path / "out.yaml"
    out.symlink_to(victim)
    atomic_write(out, "new")
    assert victim.read_text() == "keep me"
    assert not out.is_symlink() and out.read_text() == "new"
    no_temp_left(tmp_path)


def test_atomic_writer_refuses_fifo_and_directory_targets(tmp_path):
    fifo = tmp_path / "f.csv"
    os.mkfifo(fifo)
    for target in (fifo, tmp_path):
        with pytest.raises(InputError, match="FIFO|directory"):
            atomic_write(target, "x")
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    no_temp_left(tmp_path)


def test_atomic_writer_temp_names_are_exclusive_and_unpredictable(tmp_path):
    seen = set()
    for _ in range(20):
        with atomic_output(tmp_path / "a.csv") as tmp:
            assert os.path.dirname(tmp) == str(tmp_path) and tmp.endswith(".csv")
            assert os.path.exists(tmp)  # created (O_EXCL) before the writer opens it
            seen.add(os.path.basename(tmp))
            with open(tmp, "w") as fh:
                fh.write("x")
    assert len(seen) == 20


def test_atomic_writer_leaves_nothing_on_failure(tmp_path):
    with pytest.raises(RuntimeError), atomic_output(tmp_path / "a.png") as tmp:
        with open(tmp, "w") as fh:
            fh.write("partial")
        raise RuntimeError("writer failed")
    assert os.listdir(tmp_path) == []


def test_written_files_keep_the_umask_permissions(tmp_path, examples_dir):
    import vaplan

    out = tmp_path / "t.yaml"
    vaplan.model.write_task(vaplan.load_task(examples_dir / "disinfection.yaml"), out)
    old = os.umask(0)
    os.umask(old)
    assert stat.S_IMODE(os.stat(out).st_mode) == 0o666 & ~old


# -- tables, markup, JSON ----------------------------------------------------------------------------
@settings(max_examples=8, deadline=None)
@given(st.integers(min_value=1, max_value=14))
def test_levels_table_in_a_pipe_has_every_level(tmp_path_factory, k):
    import io
    from contextlib import redirect_stdout

    path = chain_file(tmp_path_factory.mktemp("chain"), k)
    buf = io.StringIO()
    with redirect_stdout(buf):
        assert main(["levels", path]) == 0
    header = next(line for line in buf.getvalue().splitlines() if line.strip().startswith("subtask"))
    assert header.split()[1:] == [str(i) for i in range(k + 1)]


def test_levels_table_on_a_narrow_terminal_is_paged_not_cut():
    import io

    from rich.console import Console
    from rich.table import Table

    from vaplan.cli._output import print_table

    buf = io.StringIO()
    con = Console(file=buf, width=60, force_terminal=True, color_system=None)

    def make(lo, hi):
        t = Table()
        t.add_column("subtask", no_wrap=True)
        for i in range(lo, hi):
            t.add_column(str(i), min_width=6, no_wrap=True)
        t.add_row("P", *[f"c{i}" for i in range(lo, hi)])
        return t

    print_table(con, make, 20)
    text = buf.getvalue()
    assert all(f"c{i}" in text for i in range(20))
    assert max(len(line) for line in text.splitlines()) <= 60


def test_cost_title_keeps_bracketed_plan(capsys, tmp_path):
    path = chain_file(tmp_path, 3)
    code, out, _ = run(capsys, "cost", path, "--autonomous", "P0,P1")
    assert code == 0
    assert re.search(r"\[P0,\s*P1\]", " ".join(out.split())), out


def test_levels_json_carries_the_global_optimum_and_gap(capsys, examples_dir):
    code, out, _ = run(capsys, "levels", examples_dir / "disinfection.yaml", "--json")
    doc = json.loads(out)
    assert code == 0
    assert doc["global_optimum"]["expected_cost"] <= doc["levels"][doc["optimal_level"]]["expected_cost"]
    assert doc["greedy_gap"] == pytest.approx(
        doc["levels"][doc["optimal_level"]]["expected_cost"] - doc["global_optimum"]["expected_cost"])


def test_json_never_carries_infinity_or_nan():
    from vaplan.cli._output import dumps

    text = dumps({"a": float("inf"), "b": [float("nan"), 1.0], "c": -float("inf")})
    assert json.loads(text) == {"a": None, "b": [None, 1.0], "c": None}
    assert "Infinity" not in text and "NaN" not in text


# -- one vocabulary ------------------------------------------------------------------------------------
def test_every_option_has_help_with_its_default():
    import argparse

    from vaplan.cli import build_parser, iter_parsers

    missing, undocumented = [], []
    for p in iter_parsers(build_parser()):
        for a in p._actions:
            if isinstance(a, argparse._HelpAction | argparse._VersionAction | argparse._SubParsersAction):
                continue
            name = f"{p.prog} {'/'.join(a.option_strings) or a.dest}"
            if not a.help:
                missing.append(name)
            elif a.option_strings and a.default not in (None, False, [], argparse.SUPPRESS) \
                    and "default" not in a.help.lower():
                undocumented.append(name)
            if not a.option_strings and a.dest in ("file", "task", "skeleton") and a.nargs is None:
                assert a.metavar == "TASK", name
    assert not missing and not undocumented, (missing, undocumented)


def test_quiet_means_no_progress_everywhere():
    from vaplan.cli import build_parser

    parser = build_parser()
    for argv in (["simulate", "t.yaml", "--optimal", "--trials", "1", "--store", "s.db", "--quiet"],
                 ["experiment", "bin-picking", "--condition", "cluttered", "--out", "d", "--quiet"]):
        args = parser.parse_args(argv)
        assert getattr(args, "no_progress", None) or getattr(args, "quiet", None)


# -- hostile task files, plan vocabulary, names ----------------------------------------------------------
def _big_task(tmp_path, cost_text: str) -> str:
    doc = ('{"format": "vaplan/1", "name": "Big", "start": "a", "subtasks": {"A": "a", "B": "b"}, "nodes": {'
           '"a": {"subtask": "A", "autonomous": {"cost": COST, "next": [{"to": "b", "p": 1}]},'
           ' "manual": {"cost": 1e308, "next": [{"to": "b", "p": 1}]}},'
           '"b": {"subtask": "B", "autonomous": {"cost": 1e308, "next": [{"to": "G", "p": 1}]},'
           ' "manual": {"cost": 1e308, "next": [{"to": "G", "p": 1}]}}, "G": {"goal": true}}}')
    path = tmp_path / "big.json"
    path.write_text(doc.replace("COST", cost_text))
    return str(path)


@pytest.mark.parametrize("make, needle", [
    (lambda d: _big_task(d, "1e308"), "overflow"),
    (lambda d: _big_task(d, "9" * 5000), "must be a finite number"),
    (lambda d: (d / "deep.json").write_text('{"a":' * 100_000 + "1" + "}" * 100_000) and str(d / "deep.json"),
     "nested too deeply"),
])
def test_hostile_task_files_are_one_line_errors(capsys, tmp_path, make, needle):
    path = make(tmp_path)
    for cmd in (["levels", path, "--json"], ["cost", path, "--json"], ["check", path]):
        code, out, err = run(capsys, *cmd)
        one_line_error(code, err, needle)
        assert "Infinity" not in out and "NaN" not in out


def test_plan_flags_are_the_same_everywhere(capsys, tmp_path):
    import vaplan

    path = chain_file(tmp_path, 4)
    ladder = vaplan.levels(vaplan.load_task(path))
    for flags, want in ((["--level", "2"], ladder.levels[2]), (["--optimal"], ladder.optimal),
                        (["--plan", "level:3"], ladder.levels[3])):
        code, out, _ = run(capsys, "cost", path, *flags, "--json")
        assert code == 0 and json.loads(out)["expected_cost"] == pytest.approx(want.expected_cost)
        code, out, _ = run(capsys, "export", path, "--to", "prism", *flags)
        assert code == 0 and out
    with pytest.raises(SystemExit) as info:  # argparse: one line, exit 2
        main(["cost", path, "--level", "2", "--optimal"])
    assert info.value.code == 2 and "not allowed with" in capsys.readouterr().err


def test_names_in_brackets_are_printed_as_text(capsys, tmp_path):
    path = tmp_path / "b.yaml"
    src = Path(chain_file(tmp_path, 2)).read_text()
    path.write_text(src.replace("name: Chain 2", "name: '[bold]Chain[/bold] [x]'"))
    for cmd in (["levels", path], ["optimum", path], ["check", path], ["cost", path, "--autonomous", "P0"]):
        code, out, _ = run(capsys, *cmd)
        assert code == 0 and "[bold]Chain[/bold] [x]" in out, (cmd, out)


def test_unknown_parameter_paths_suggest_the_nearest(tmp_path):
    import vaplan
    from vaplan.analysis import OnlinePlanner
    from vaplan.errors import PlanError

    planner = OnlinePlanner(vaplan.load_task(chain_file(tmp_path, 3)))
    with pytest.raises(PlanError, match=r"did you mean 'nodes\.n1\.manual\.cost'"):
        planner.update({"nodes.n1.manul.cost": 3.0})
    with pytest.raises(PlanError, match=r"did you mean 'nodes\.n[0-9]\.manual\.cost'"):
        planner.update({"nodes.nx.manual.cost": 3.0})


def test_uncertainty_text_has_plan_probabilities_and_warns_on_unfitted(capsys, tmp_path):
    path = chain_file(tmp_path, 3)
    code, out, err = run(capsys, "uncertainty", path, "--samples", "50")
    assert code == 0
    assert "P(plan optimal)" in out
    assert "warning:" in err and "no fitted annotations" in err
