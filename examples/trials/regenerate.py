"""Regenerate the shipped trial log from the task files: ``python examples/trials/regenerate.py``.

``disinfection_trials.csv`` is what ``vaplan trials synth`` samples from ``examples/disinfection.yaml``
(Table 5.1 averages) for six operators, plus a low performer ``low1`` whose manual modules follow
``examples/disinfection_low_performer.yaml`` (Table 5.3): the worked example of docs/trials.md. The
log is generated, never edited: change a task file and run this script (``tests/data/test_data_examples.py``
runs it and fails when the shipped log is not what the task files give). ``--out DIR`` writes elsewhere.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

HERE = pathlib.Path(__file__).resolve().parent
EXAMPLES = HERE.parent

#: ``vaplan trials synth`` arguments after the task file (docs/trials.md shows the same command).
SYNTH = ("--trials", "140", "--operators", "7", "--operator-names", "op1,op2,op3,op4,op5,op6,low1",
         "--operator-task", "low1=examples/disinfection_low_performer.yaml",
         "--seed", "2024", "--recovery", "--retry-rate", "0.1", "--learning", "0.3", "--condition", "lab",
         "--decimals", "2")


def argv(out: pathlib.Path) -> list[str]:
    """The ``vaplan`` command line that writes the log into ``out`` (paths relative to the checkout)."""
    return ["trials", "synth", "examples/disinfection.yaml", *SYNTH, "-o", str(out / "disinfection_trials.csv")]


def main(args: list[str] | None = None) -> int:
    import os

    from vaplan.cli import main as vaplan

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=pathlib.Path, default=HERE, help="directory to write to (default: here)")
    out = p.parse_args(args).out.resolve()
    os.chdir(EXAMPLES.parent)  # the command's paths are relative to the checkout
    return vaplan(argv(out))


if __name__ == "__main__":
    sys.exit(main())
