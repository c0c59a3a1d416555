"""What a command imports before it answers: the parser and ``--help`` need only the standard library
and vaplan's light modules, ``check`` adds the YAML reader and rich, and no command loads an extra it
does not use (each case runs in a fresh interpreter)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from vaplan.cli import COMMAND_MODULES, COMMANDS, build_parser
from vaplan.model import parse_task, write_task
from vaplan.testing import random_task_dict

#: vaplan modules the parser may import: the command modules and what their tops import.
LIGHT = {"vaplan", "vaplan.cli", "vaplan.cli._output", "vaplan.errors", "vaplan._checks", "vaplan._files",
         "vaplan._text", "vaplan.sim", "vaplan.sim.cells",  # sim.cells: the cell names, no cell imported
         *COMMAND_MODULES}
#: Third-party packages only a command that needs them may import.
EXTRAS = ("numpy", "numba", "llvmlite", "scipy", "matplotlib", "fastapi", "starlette", "uvicorn", "mujoco",
          "dask", "distributed", "pyarrow", "pandas", "sqlalchemy", "psycopg", "rospy", "cyclonedds", "zenoh",
          "py_trees", "cv2", "PIL", "hypothesis", "yaml")

_RUN = """
import contextlib, io, json, sys
out = io.StringIO()
with contextlib.redirect_stdout(out):
    if sys.argv[1] == "--build":
        from vaplan.cli import build_parser
        for cmd in sys.argv[2:]:
            build_parser(cmd).format_help()
        code = 0
    else:
        from vaplan.cli import main
        try:
            code = main(sys.argv[1:])
        except SystemExit as exc:
            code = exc.code
print(json.dumps({"code": code, "out": out.getvalue(), "modules": sorted(sys.modules)}))
"""


def _modules(*argv: str) -> set[str]:
    """The modules a fresh interpreter holds after running ``vaplan ARGV`` (minus those of a bare
    interpreter), checking the command succeeded."""
    got = json.loads(subprocess.run([sys.executable, "-c", _RUN, *argv], capture_output=True, text=True,
                                    check=True).stdout)
    assert got["code"] == 0, got["out"]
    bare = subprocess.run([sys.executable, "-c", "import sys; print(' '.join(sys.modules))"], capture_output=True,
                          text=True, check=True).stdout.split()
    return set(got["modules"]) - set(bare)


def _third_party(modules: set[str]) -> set[str]:
    return {m.split(".")[0] for m in modules} - set(sys.stdlib_module_names) - {"vaplan"}


def test_the_parser_and_help_import_only_the_standard_library_and_light_vaplan_modules():
    for argv in (["--help"], ["--build", *COMMANDS]):
        mods = _modules(*argv)
        assert not _third_party(mods), argv
        assert {m for m in mods if m.split(".")[0] == "vaplan"} <= LIGHT, argv


def test_each_command_builds_only_its_own_module():
    for cmd, module in COMMANDS.items():
        sub = next(a for a in build_parser(cmd)._actions if a.dest == "command")
        assert cmd in sub.choices
        owners = {COMMANDS[c] for c in sub.choices}
        assert owners == {module}, (cmd, owners)


def test_the_registry_names_every_command_in_help_order():
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    assert list(sub.choices) == list(COMMANDS)


@pytest.fixture(scope="module")
def task_20(tmp_path_factory):
    path = tmp_path_factory.mktemp("imports") / "t20.yaml"
    write_task(parse_task(random_task_dict(20, n_nodes=20, n_subtasks=6), warn=False), path)
    return path


def test_check_imports_no_numerical_library(examples_dir, task_20):
    for f in [task_20, *sorted(examples_dir.glob("*.yaml"))]:
        mods = _modules("check", str(f))
        assert _third_party(mods) <= {"ruamel", "_ruamel_yaml", "rich", "markdown_it", "mdurl", "pygments"}, f
        assert not {m for m in mods if m.startswith(("vaplan.engine", "vaplan.planners", "vaplan.analysis"))}, f


@pytest.mark.parametrize("cmd", ["levels", "cost", "optimum", "vap"])
def test_planner_commands_load_no_extra_they_do_not_use(cmd, examples_dir):
    mods = _modules(cmd, str(examples_dir / "pick_and_place_vap.yaml"))
    extras = {m.split(".")[0] for m in mods} & set(EXTRAS)
    assert extras <= {"numpy", "numba", "llvmlite", "scipy", "yaml"}, extras  # the engine's own


def test_a_small_sweep_runs_in_process_without_dask(examples_dir):
    files = [str(examples_dir / "disinfection.yaml"), str(examples_dir / "disinfection_low_performer.yaml")]
    for argv in (["sweep", *files], ["sweep", files[0], "--grid", "nodes.align.manual.cost=30,40"]):
        mods = _modules(*argv)
        assert not {m.split(".")[0] for m in mods} & {"dask", "distributed"}, argv
