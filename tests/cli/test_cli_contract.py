"""The output contract, command by command: ``--json`` carries everything the text shows.

Each test runs a command twice, as text (in a pipe, as a script sees it) and with ``--json``, reads
the text's fields back (table cells, the numbers of its summary lines) and finds each in the JSON,
printed as the text prints it.
"""

from __future__ import annotations

import json
import math
import re

import pytest

from vaplan.cli import main

EX = "pick_and_place_vap.yaml"


def run(capsys, *argv) -> tuple[str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert code == 0, err
    return out, err


def both(capsys, *argv):
    text, _ = run(capsys, *argv)
    doc = json.loads(run(capsys, *argv, "--json")[0])
    return text, doc


def g4(x) -> str:
    """How the text prints a cost (``.4g``; ``-`` for null)."""
    return "-" if x is None else f"{x:.4g}"


def boxed(text: str) -> list[list[str]]:
    """The body rows of the box-drawn tables in ``text``, as cells."""
    return [[c.strip() for c in line.strip().strip("│").split("│")] for line in text.splitlines()
            if line.startswith("│")]


def number(pattern: str, text: str) -> str:
    m = re.search(pattern, text)
    assert m, (pattern, text)
    return m.group(1)


@pytest.fixture(scope="module")
def store(tmp_path_factory, examples_dir):
    """A trial store of the disinfection task: three operators, every level."""
    path = tmp_path_factory.mktemp("contract") / "trials.db"
    task = str(examples_dir / "disinfection.yaml")
    assert main(["trials", "synth", task, "--trials", "24", "--operators", "3", "--levels", "all",
                 "--skill-sd", "0.3", "--store", str(path)]) == 0
    return path


def test_levels(capsys, examples_dir):
    f = examples_dir / "disinfection.yaml"
    text, doc = both(capsys, "levels", f)
    lines = text.splitlines()
    k = len(doc["levels"])
    head = next(i for i, line in enumerate(lines) if line.split()[:1] == ["subtask"])
    assert lines[head].split()[1:] == [str(lv["level"]) for lv in doc["levels"]]
    rows = {line.split()[0]: line.split()[-k:] for line in lines[head + 2:] if line.strip()
            and not line.startswith(("optimal", "A/M"))}
    for s in doc["subtasks"]:
        assert rows[s] == ["A" if s in lv["autonomous"] else "M" for lv in doc["levels"]], s
    assert rows["E(start)"] == [g4(lv["expected_cost"]) for lv in doc["levels"]]
    assert rows["P(goal)"] == [f"{lv['success_probability']:.3g}" for lv in doc["levels"]]
    summary = next(line for line in lines if line.startswith("optimal level"))
    best = doc["global_optimum"]
    assert summary == (f"optimal level: {doc['optimal_level']} (E = {g4(doc['levels'][doc['optimal_level']]['expected_cost'])} "
                       f"{doc['units']}); curve {'convex' if doc['convex'] else 'not convex'}; global optimum E = "
                       f"{g4(best['expected_cost'])} ({best['method']}), greedy gap {g4(doc['greedy_gap'])}")


def test_cost(capsys, examples_dir):
    text, doc = both(capsys, "cost", examples_dir / "bin_picking_cluttered.yaml", "--optimal")
    assert f"[{', '.join(doc['autonomous'])}]" in text and f"E ({doc['units']})" in text
    rows = boxed(text)
    assert [r[0] for r in rows] == list(doc["nodes"])
    for nid, subtask, mode, e in rows:
        assert doc["node_modes"][nid] == {"subtask": subtask or None, "mode": mode}
        assert e == g4(doc["nodes"][nid])
    assert number(r"E\(start\) = (\S+)", text) == g4(doc["expected_cost"])
    assert number(r"success probability (\S+)", text) == f"{doc['success_probability']:.6g}"


def test_optimum(capsys, examples_dir):
    text, doc = both(capsys, "optimum", examples_dir / "bin_picking_cluttered.yaml")
    assert f"global optimum by {doc['method']}" in text
    assert number(r"autonomous: (.*)", text) == ", ".join(doc["autonomous"])
    assert number(r"expected cost: (\S+)", text) == g4(doc["expected_cost"])
    assert number(r"success probability: (\S+)", text) == f"{doc['success_probability']:.6g}"
    assert f"VAP+ optimal level {doc['vap_optimal_level']}: {g4(doc['vap_optimal_cost'])} {doc['units']}" in text
    assert number(r"greedy gap (\S+)\)", text) == g4(doc["greedy_gap"])


def test_vap(capsys, examples_dir):
    text, doc = both(capsys, "vap", examples_dir / EX)
    assert f"ranking: {', '.join(doc['ranking'])}" in text
    assert boxed(text) == [[str(lv["level"]), ", ".join(lv["autonomous"]) or "-", f"{lv['one_pass_probability']:.4f}",
                            f"{lv['success_probability']:.4f}",
                            g4(lv["total_cost"]), g4(lv["expected_cost"])] for lv in doc["levels"]]


def test_check(capsys, examples_dir):
    f = examples_dir / "bin_picking_cluttered.yaml"
    text, doc = both(capsys, "check", f)
    assert f"ok {doc['file']}: {doc['task']}" in text
    assert (f"{doc['nodes']} nodes ({len(doc['goals'])} goal), {doc['outcomes']} outcomes, start {doc['start']}"
            in text)
    assert f"{doc['subtasks']} subtasks; K = {len(doc['switchable'])} switchable: {', '.join(doc['switchable'])}" in text
    assert ("fixed: " + ", ".join(f"{s} ({k})" for s, k in doc["fixed"].items()) in text) == bool(doc["fixed"])
    assert f"repeated at several switchable nodes: {', '.join(doc['repeated'])}" in text
    assert [line.split("warning: ", 1)[1] for line in text.splitlines() if "warning: " in line] == doc["warnings"]


def test_sensitivity(capsys, examples_dir):
    text, doc = both(capsys, "sensitivity", examples_dir / "disinfection.yaml", "--top", "8")
    assert f"optimal plan (exact): {', '.join(doc['plan'])}; VAP+ optimal level {doc['optimal_level']}" in text
    by_path = {p["path"]: p for p in doc["parameters"]}
    rows = boxed(text)
    assert len(rows) == 8
    for path, value, low, at_low, high, at_high, margin in rows:
        p = by_path[path.removesuffix(" (default)")]
        assert path.endswith(" (default)") == p["defaulted"]
        assert (value, low) == (g4(p["value"]), g4(p["low"]))
        assert high == ("never finishes" if p["high"] is None else g4(p["high"]))
        for side, cell in (("low", at_low), ("high", at_high)):
            end = p[f"{side}_end"]
            if end == "flip":
                plan = p["flips_to"][side]
                assert cell == f"flip to {', '.join(plan) or '(all manual)'}"
            else:
                assert cell == end
        rel = "" if p["relative_margin"] is None else f" ({100 * p['relative_margin']:.3g} %)"
        assert margin == g4(p["margin"]) + rel
    never = sum(p["low_end"] != "flip" and p["high_end"] != "flip" for p in doc["parameters"])
    assert f"{never} parameters never flip the plan" in text
    can = len(doc["parameters"]) - never
    assert f"8 of the {can} parameters that can flip the plan shown" in text


def test_sensitivity_zero_values_get_absolute_margins(capsys, examples_dir):
    _, doc = both(capsys, "sensitivity", examples_dir / "disinfection.yaml", "--top", "100")
    zeros = [p for p in doc["parameters"] if p["value"] == 0 and p["margin"] is not None]
    assert zeros and all(p["relative_margin"] is None for p in zeros)
    text, _ = run(capsys, "sensitivity", examples_dir / "disinfection.yaml", "--top", "100")
    for row in boxed(text):
        if row[1] == "0":
            assert "%" not in row[-1], row


def test_uncertainty(capsys, examples_dir):
    f = examples_dir / "disinfection.yaml"
    text, doc = both(capsys, "uncertainty", f, "--samples", "300")
    for lv in doc["levels"]:
        assert (f"level {lv['level']:2d}: median {g4(lv['median'])} [{g4(lv['low'])}, {g4(lv['high'])}]"
                f"  P(optimal) {lv['p_optimal']:.3f}") in text
    for plan in doc["plans"] or []:
        assert f"P(plan optimal) {plan['p_optimal']:.3f}: autonomous {{{', '.join(plan['autonomous']) or '(all manual)'}}}" in text


def test_diagnostics(capsys, examples_dir, store):
    text, doc = both(capsys, "diagnostics", examples_dir / "disinfection.yaml", "--store", store)
    tables = boxed(text)
    pts, eq, rob = doc["f_H"]["points"], doc["eq_3_36"]["rows"], doc["robustness"]["rows"]
    assert len(tables) == len(pts) + len(eq) + len(rob)
    for row, p in zip(tables, pts, strict=False):
        assert row == [str(p["j"]), p["subtask"], g4(p["mu_A"]), g4(p["mu_M"]), g4(p["fit"]), g4(p["delta_mu_M"]),
                       str(p["operators"]), g4(p["envelope"]), g4(p["r"])]
    closest = doc["eq_3_36"]["closest_level"]
    for row, r in zip(tables[len(pts):], eq, strict=False):
        assert row == [str(r["level"]), r["subtask"], g4(r["mu_prime"]), g4(r["rhs"]),
                       g4(r["difference"]) + (" *" if closest == r["level"] else "")]
    for row, r in zip(tables[len(pts) + len(eq):], rob, strict=True):
        holds = "-" if r["holds"] is None else ("holds" if r["holds"] else "fails")
        assert row == [str(r["j"]), r["subtask"], g4(r["mu_M"]), g4(r["odds"]), g4(r["ratio"]), holds]
    why = doc["eq_3_36"]["closest_level_unknown"]
    assert f"closest to equality at level {closest if closest is not None else f'- ({why})'}" in text
    if closest is None:
        assert "no operator spread" not in why  # the store gives a spread: the text says what is missing
    assert f"VAP+ optimal level {doc['vap_optimal_level']} (E = {g4(doc['vap_optimal_cost'])})" in text
    assert f"greedy gap {g4(doc['greedy_gap'])}" in text


def test_compare(capsys, examples_dir, store):
    text, doc = both(capsys, "compare", examples_dir / "disinfection.yaml", "--store", store)
    assert text.splitlines()[0] == f"{doc['task']}: predicted vs measured cost per autonomy level ({doc['units']})"
    rows = [line.split() for line in text.splitlines()[2:2 + len(doc["levels"])]]
    for cells, lv in zip(rows, doc["levels"], strict=True):
        se = "-" if lv["stderr"] is None else f"{lv['stderr']:.2f}"
        assert cells == [str(lv["level"]), f"{lv['predicted']:.2f}", f"{lv['measured']:.2f}", str(lv["n"]), se,
                         f"{lv['success_probability']:.3f}/{lv['measured_success']:.3f}"]
    assert f"Av. error: {100 * doc['average_error']:+.1f}%" in text


def test_sweep(capsys, examples_dir):
    files = [examples_dir / "disinfection.yaml", examples_dir / "disinfection_low_performer.yaml"]
    text, doc = both(capsys, "sweep", *files)
    rows = text.splitlines()[1:]
    for line, r in zip(rows, doc["plans"], strict=True):
        assert line.split()[:4] == [r["name"], str(r["optimal_level"]), g4(r["level_cost"]), g4(r["optimum_cost"])]
        assert line.endswith(", ".join(r["optimum_plan"]) or "(all manual)")


def test_simulate(capsys, examples_dir, tmp_path):
    argv = ("simulate", examples_dir / EX, "--optimal", "--trials", "120", "--seed", "3", "--quiet")
    text, _ = run(capsys, *argv, "--store", tmp_path / "a.db")
    doc = json.loads(run(capsys, *argv, "--store", tmp_path / "b.db", "--json")[0])
    assert f"autonomous: {', '.join(doc['plan'])}; seed {doc['seed']}" in text
    assert (f"trials {doc['trials']} (success {doc['successes']}, fault {doc['faults']}), {doc['n_events']} executions"
            in text)
    assert f"measured mean trial cost {doc['measured']:.4g}" in text and f"+- {doc['stderr']:.2g}" in text
    assert f"predicted E(start)       {doc['predicted']:.4g}" in text
    assert f"z = {doc['z']:+.2f}" in text and f"two-sided p = {doc['z_p_value']:.2g}" in text
    assert doc["z_p_value"] == pytest.approx(math.erfc(abs(doc["z"]) / math.sqrt(2)))
    assert (f"success probability      {doc['success_probability']:.4g} predicted, {doc['measured_success']:.4g} "
            "measured") in text


def test_trials_import_and_fit(capsys, examples_dir, tmp_path, store):
    log = tmp_path / "log.csv"
    run(capsys, "trials", "export", "--store", store, "-o", log)
    text, _ = run(capsys, "trials", "import", log, "--store", tmp_path / "a.db")
    doc = json.loads(run(capsys, "trials", "import", log, "--store", tmp_path / "b.db", "--json")[0])
    (s,) = doc["imports"]
    assert (f"{s['file']}: {s['rows']} rows read, {s['added']} added, {s['duplicates']} duplicates, "
            f"{s['rejected']} rejected ({s['format']})") in text
    _, err = run(capsys, "fit", examples_dir / "disinfection.yaml", "--store", store, "-o", tmp_path / "f.yaml")
    out, _ = run(capsys, "fit", examples_dir / "disinfection.yaml", "--store", store, "-o", tmp_path / "g.yaml",
                 "--json")
    fit = json.loads(out)
    assert f"fitted task (from {fit['events']} events) written to {tmp_path / 'f.yaml'}" in err
