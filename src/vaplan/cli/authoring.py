"""Writing task files: ``vaplan init`` (a commented starting file) and ``vaplan schema`` (the JSON
Schema of ``vaplan/1``, for editors)."""

from __future__ import annotations

import argparse
import json
import os
import sys

__all__ = ["register", "starting_file"]

#: ``vaplan init``'s file: the README tutorial's pick, every key explained. ``{name}`` is filled in.
TEMPLATE = """\
# {file}: a vaplan task file (format vaplan/1), written by `vaplan init`.
#
# A task is a graph: nodes are states, each assignable node belongs to a subtask that the robot
# (autonomous) or the operator (manual) does. A plan says, per subtask, who does it; vaplan finds
# the plans with the lowest expected cost. Edit the numbers to your measurements, then:
#   vaplan check {file}      # validate (one line naming the key path on a mistake)
#   vaplan levels {file}     # the autonomy levels and the optimal one
# Editor completion: `vaplan schema -o vaplan-1.schema.json`, then un-comment the next line
# (the YAML language server reads it):
#   # yaml-language-server: $schema=vaplan-1.schema.json
# The format: README.md, "Task file format vaplan/1".
format: vaplan/1
name: {name}
units: s                 # the unit of every cost below (a label)

start: S                 # the node where the task starts

subtasks:                # subtask id -> description; the order breaks ties between equal plans
  locate: Find the object
  grasp: Grasp and lift

nodes:
  # A fixed step: no plan assigns it. `next` lists its outcomes: where it goes, with probability p.
  S: {{fixed: {{next: [{{to: find, p: 1}}]}}}}

  # An assignable node: its subtask, and a mode per module (autonomous, manual or both).
  find:
    subtask: locate
    autonomous:
      cost: 2            # the module's mean cost (here: seconds), paid whenever it runs
      next:              # outcomes; p in (0, 1], summing to at most 1
        - {{to: take, p: 0.9}}
      # The missing mass (1 - 0.9) is the failure. It costs failure_cost and then continues at
      # failure_to (here: a restart from S). Without failure_to a failure ends the task.
      failure_cost: 15
      failure_to: S
    manual:
      cost: 6
      next: [{{to: take, p: 0.99}}]
      failure_cost: 15
      failure_to: S

  take:
    subtask: grasp
    autonomous: {{cost: 1, next: [{{to: G, p: 0.6}}], failure_cost: 15, failure_to: S}}
    manual: {{cost: 5, next: [{{to: G, p: 0.97}}], failure_cost: 15, failure_to: S}}

  G: {{goal: true}}       # a goal: the task succeeded (several goals are allowed)
"""

YAML_EXTS = (".yaml", ".yml")


def starting_file(path: str) -> str:
    """The text ``vaplan init`` writes for ``path`` (the task named after the file)."""
    stem = os.path.splitext(os.path.basename(path))[0] or "task"
    name = stem.replace("_", " ").replace("-", " ").strip() or "task"
    return TEMPLATE.format(name=json.dumps(name), file=os.path.basename(path))


def _init(args) -> int:
    from vaplan._files import check_output, create_new

    check_output(args.file, exts=YAML_EXTS, place="TASK")
    create_new(args.file, starting_file(args.file))
    print(f"written to {args.file} (check it: vaplan check {args.file})", file=sys.stderr)
    return 0


def _schema(args) -> int:
    from vaplan.model import json_schema

    text = json.dumps(json_schema(), indent=2) + "\n"
    if args.output:
        from vaplan._files import atomic_write

        atomic_write(args.output, text)
        print(f"written to {args.output}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("init", help="write a commented starting task file (never overwrites one)",
                       description="Write a commented vaplan/1 task file to start from; refuses an existing file.")
    p.add_argument("file", metavar="TASK", help="the new task file (.yaml or .yml)")
    p.set_defaults(handler=_init)

    p = sub.add_parser("schema", help="print the JSON Schema of vaplan/1 task files (for editors)",
                       description="The JSON Schema (draft 2020-12) of vaplan/1, derived from the validator's tables.")
    p.add_argument("-o", "--output", metavar="FILE", help="write here instead of stdout")
    p.set_defaults(handler=_schema)
