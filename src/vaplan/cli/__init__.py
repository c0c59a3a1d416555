"""The ``vaplan`` command line: argument parsing and output formatting only.

Each command group lives in its own module exposing ``register(subparsers)``; a command's handler
takes the parsed ``argparse.Namespace`` and returns an exit code. ``VaplanError`` becomes one line on
stderr per problem (several for a file with several broken places: at most 20, then their count) and
exit 2; anything else is a bug (exit 1, traceback kept for the report). Control characters in
messages are escaped (:func:`vaplan.cli._output.printable`).

Start-up is kept short by two rules:

- a command module imports, at its top, only the standard library and vaplan's light modules
  (:mod:`vaplan.errors`, :mod:`vaplan._checks`, :mod:`vaplan._files`); its handlers import what they
  need (numpy, rich, matplotlib, the web stack, MuJoCo, Dask) when they run;
- :data:`COMMANDS` says which module registers each command, so ``vaplan levels ...`` builds only
  the parsers of :mod:`vaplan.cli.planner`; ``vaplan --help`` and an unknown command build them all.

Adding a command: write its ``register`` part and handler in a module (a new one, or the group it
belongs to) and add one line to :data:`COMMANDS` (a new module goes where its first command should
appear in ``vaplan --help``). ``tests/cli/test_cli_imports.py`` checks both rules.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings
from collections.abc import Sequence

from vaplan.errors import VaplanError, VaplanWarning

#: Top-level command -> the module whose ``register(subparsers)`` adds it. Modules register in the
#: order they first appear here (the order of ``vaplan --help``).
COMMANDS: dict[str, str] = {
    "levels": "vaplan.cli.planner",
    "cost": "vaplan.cli.planner",
    "optimum": "vaplan.cli.planner",
    "contexts": "vaplan.cli.planner",
    "vap": "vaplan.cli.planner",
    "check": "vaplan.cli.planner",
    "export": "vaplan.cli.planner",
    "convert": "vaplan.cli.planner",
    "warm-up": "vaplan.cli.planner",
    "trials": "vaplan.cli.data",
    "fit": "vaplan.cli.data",
    "compare": "vaplan.cli.data",
    "rosfuse": "vaplan.cli.rosfuse",
    "ros": "vaplan.cli.ros",
    "simulate": "vaplan.cli.runtime",
    "experiment": "vaplan.cli.experiment",
    "study": "vaplan.cli.study",
    "serve": "vaplan.cli.web",
    "sensitivity": "vaplan.cli.analysis",
    "uncertainty": "vaplan.cli.analysis",
    "diagnostics": "vaplan.cli.analysis",
    "report": "vaplan.cli.analysis",
    "sweep": "vaplan.cli.analysis",
    "init": "vaplan.cli.authoring",
    "schema": "vaplan.cli.authoring",
    "draw": "vaplan.cli.draw",
}
#: The command modules, in help order.
COMMAND_MODULES: tuple[str, ...] = tuple(dict.fromkeys(COMMANDS.values()))


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2, like any other bad input
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``vaplan`` parser: every command, or only the commands of the module that registers
    ``command`` (what :func:`main` builds to run one command; an unknown name builds them all)."""
    from vaplan import __version__

    parser = _Parser(prog="vaplan", description="Variable autonomy planning for human-robot teams.")
    parser.add_argument("--version", action="version", version=f"vaplan {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    modules = (COMMANDS[command],) if command in COMMANDS else COMMAND_MODULES
    for name in modules:
        importlib.import_module(name).register(sub)
    for p in iter_parsers(parser):
        _document_defaults(p)
    return parser


def iter_parsers(parser: argparse.ArgumentParser):
    """``parser`` and every sub-command parser below it."""
    yield parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for p in dict.fromkeys(action.choices.values()):
                yield from iter_parsers(p)


def _document_defaults(parser: argparse.ArgumentParser) -> None:
    """Every option's help says its default, and a task-file positional is called ``TASK``
    (one place, so no command can forget)."""
    for a in parser._actions:
        if not a.option_strings and a.dest in ("file", "task", "skeleton") and a.nargs is None:
            a.metavar = "TASK"
        if not a.option_strings or a.help in (None, argparse.SUPPRESS):
            continue
        d = a.default
        if d is None or d is False or d == argparse.SUPPRESS or d == [] or "default" in a.help.lower():
            continue
        a.help = f"{a.help} (default {d})"


def _show_warning(message, category, filename, lineno, file=None, line=None):
    if issubclass(category, VaplanWarning):
        from vaplan.cli._output import printable

        print(f"warning: {printable(message)}", file=sys.stderr)
    else:  # pragma: no cover
        print(warnings.formatwarning(message, category, filename, lineno, line), file=sys.stderr, end="")


def print_error(exc: VaplanError) -> None:
    """``vaplan: error: ...`` on stderr: one line per problem of ``exc``, then their count when
    there are several (:meth:`vaplan.errors.VaplanError.lines`)."""
    from vaplan.cli._output import printable

    sys.stderr.write("".join(f"vaplan: error: {printable(line)}\n" for line in exc.lines()))


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``vaplan`` console script."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv[0] if argv else None)
    args = parser.parse_args(argv)
    warnings.showwarning = _show_warning
    try:
        from vaplan.cli._output import check_outputs

        check_outputs(args)  # output paths first: a bad one costs nothing and leaves nothing behind
        from vaplan.cli._firstrun import compile_notice

        with compile_notice():
            code = args.handler(args)
    except VaplanError as exc:
        print_error(exc)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # pragma: no cover - e.g. `vaplan ... | head`
        return 0
    return int(code or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
