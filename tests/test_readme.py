"""The README's five-minute tutorial, run as written: every code block of that section in order, in
a fresh directory, with the installed ``vaplan`` (through ``.venv/bin/activate``, as the tutorial
says), and the numbers its text quotes checked against what the commands print."""

from __future__ import annotations

import json
import os
import pathlib
import re
import subprocess
import sys

import vaplan
from support import require
from vaplan.model import task_to_dict
from vaplan.testing import TOY_TASKS

README = pathlib.Path(__file__).resolve().parent.parent / "README.md"


def tutorial() -> tuple[str, list[tuple[str, str]]]:
    """The tutorial section's text and its fenced code blocks, ``(language, body)`` in order."""
    text = README.read_text(encoding="utf-8")
    start = text.index("## Five-minute tutorial")
    end = text.index("\n## ", start + 1)
    section = text[start:end]
    return section, re.findall(r"^```(\w+)\n(.*?)^```", section, re.S | re.M)


def run_block(lang: str, body: str, cwd: pathlib.Path, env: dict) -> str:
    """Run one block as a reader would in one terminal: a shell block's environment (an activated
    ``.venv``) carries over to the next block (``env`` is updated in place)."""
    if lang == "yaml":
        name = re.match(r"# (\S+)\n", body)
        assert name, "a YAML block of the tutorial starts with '# FILE' naming the file it is"
        (cwd / name.group(1)).write_text(body, encoding="utf-8")
        return ""
    saved = cwd / ".env-after-block"
    argv = {"sh": ["bash", "-e", "-c", f"{body}\nenv -0 > {saved}"], "python": [sys.executable, "-c", body]}[lang]
    proc = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"{lang} block failed ({proc.returncode}):\n{body}\n{proc.stderr}"
    if lang == "sh":
        env.clear()
        env.update(kv.split("=", 1) for kv in saved.read_text().split("\0") if "=" in kv)
        saved.unlink()
    return proc.stdout


def test_the_tutorial_runs_as_written(tmp_path):
    activate = pathlib.Path(sys.prefix, "bin", "activate")
    require(activate.is_file(), f"a virtual environment for the tests ({activate})")
    (tmp_path / ".venv").symlink_to(sys.prefix, target_is_directory=True)
    env = {k: v for k, v in os.environ.items() if k != "VIRTUAL_ENV"}
    env["PATH"] = "/usr/bin:/bin"  # vaplan comes from the activated .venv, nowhere else
    section, blocks = tutorial()
    assert [lang for lang, _ in blocks] == ["yaml", "sh", "sh", "python"]
    outputs = [run_block(lang, body, tmp_path, env) for lang, body in blocks]
    assert "ok pick.yaml" in outputs[1] and "optimal level: 1" in outputs[1]
    for made in ("pick.png", "pick.prism"):
        assert (tmp_path / made).stat().st_size > 0, made

    # the numbers the text quotes are the ones the commands print
    section = " ".join(section.split())  # the text's line breaks are not part of what it says
    ladder = json.loads(run_block("sh", "vaplan levels pick.yaml --json", tmp_path, env))
    costs = [lv["expected_cost"] for lv in ladder["levels"]]
    for level, cost in enumerate(costs):
        assert f"{cost:.4g} s at level {level}" in section, (level, cost)
    assert ladder["optimal_level"] == 1 and "The optimal level is the cheapest, here 1." in section
    assert all(lv["success_probability"] == 1.0 for lv in ladder["levels"])
    assert "P(goal) is 1 at every level" in section
    task = vaplan.load_task(tmp_path / "pick.yaml")
    miss = 1 - task.nodes["take"].modes["autonomous"].groups[0].success_probability
    assert f"fails {100 * miss:.0f} % of the time" in section
    # the tutorial says a failure restarts: the file says so too
    groups = [g for n in task.nodes.values() for m in n.modes.values() for g in m.groups if g.failure_probability]
    assert groups and all(g.failure_to == "S" and g.failure_cost == 15 for g in groups)
    assert "failure_to: S" in section and "costs 15 s" in section


def test_the_tutorial_file_is_the_toy_pick_task():
    """``vaplan.testing.toy_task("pick")`` (docstrings, tests) is the tutorial's pick.yaml."""
    _, blocks = tutorial()
    (yaml,) = [body for lang, body in blocks if lang == "yaml"]
    assert task_to_dict(vaplan.loads_task(yaml)) == task_to_dict(vaplan.loads_task(TOY_TASKS["pick"]))


def _section(title: str) -> list[tuple[str, str]]:
    text = README.read_text(encoding="utf-8")
    start = text.index(f"## {title}")
    end = text.index("\n## ", start + 1)
    return re.findall(r"^```(\w+)\n(.*?)^```", text[start:end], re.S | re.M)


def _run_section(title: str, tmp_path, capsys) -> list[str]:
    """A section's YAML files written, its ``vaplan`` lines run (in-process), their outputs."""
    import shlex

    from vaplan.cli import main

    outs = []
    for lang, body in _section(title):
        if lang == "yaml":
            name = re.match(r"# (\S+)\n", body)
            assert name, "a YAML block starts with '# FILE'"
            (tmp_path / name.group(1)).write_text(body, encoding="utf-8")
            continue
        assert lang == "sh"
        for line in body.strip().splitlines():
            argv = shlex.split(line)
            assert argv[0] == "vaplan"
            argv = [str(tmp_path / a) if (tmp_path / a).is_file() else a for a in argv[1:]]
            assert main(argv) == 0, line
            outs.append(capsys.readouterr().out)
    return outs


def test_the_modes_section_runs_and_its_numbers_hold(tmp_path, capsys):
    levels, auto, plan = _run_section("More than two modes", tmp_path, capsys)
    task = vaplan.load_task(tmp_path / "graded.yaml")
    res = vaplan.levels(task)
    assert [lv.expected_cost for lv in res.levels] == [9.0, 6.6, 4.8]
    assert [(lv.switched, lv.mode) for lv in res.levels] == [(None, None), ("P1", "autonomous"), ("P6", "assisted")]
    assert "optimal level: 2 (E = 4.8 s)" in levels
    assert "expected cost E(start) = 4.8 s" in auto and "assisted" in auto
    assert "expected cost E(start) = 7 s" in plan


def test_the_contexts_section_runs_and_its_numbers_hold(tmp_path, capsys):
    report, glare = _run_section("Contexts", tmp_path, capsys)
    from vaplan.planners import contexts

    res = contexts(vaplan.load_task(tmp_path / "scenes.yaml"), accuracy=0.8)
    assert [c.expected_cost for c in res.contexts] == [4.8, 7.0]
    assert res.blind.expected_cost == 7.0
    assert abs(res.aware_expected_cost - 5.46) < 1e-12 and abs(res.value_of_scene_analysis - 1.54) < 1e-12
    assert abs(res.value_at_accuracy - 0.824) < 1e-12
    assert "value of scene analysis (blind - aware): 1.54 s" in report and "value 0.824 s" in report
    assert "expected cost E(start) = 14.6 s" in glare
