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
