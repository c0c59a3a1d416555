"""The ``vaplan`` command line: argument parsing and output formatting only.

Each command group lives in its own module exposing ``register(subparsers)``; a command's handler
takes the parsed ``argparse.Namespace`` and returns an exit code. ``VaplanError`` becomes one line on
stderr per problem (several for a file with several broken places: at most 20, then their count) and
exit 2; anything else is a bug (exit 1, traceback kept for the report). Control characters in
messages are escaped (:func:`vaplan.cli._output.printable`).
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings
from collections.abc import Sequence

from vaplan.errors import VaplanError, VaplanWarning

#: Modules that contribute sub-commands, in help order. Add a line to plug a new command group in.
COMMAND_MODULES: tuple[str, ...] = (
    "vaplan.cli.planner",
    "vaplan.cli.data",
    "vaplan.cli.rosfuse",
    "vaplan.cli.ros",
    "vaplan.cli.runtime",
    "vaplan.cli.experiment",
    "vaplan.cli.web",
    "vaplan.cli.analysis",
)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2, like any other bad input
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    from vaplan import __version__

    parser = _Parser(prog="vaplan", description="Variable autonomy planning for human-robot teams.")
    parser.add_argument("--version", action="version", version=f"vaplan {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in COMMAND_MODULES:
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
    parser = build_parser()
    args = parser.parse_args(argv)
    warnings.showwarning = _show_warning
    try:
        from vaplan.cli._output import check_outputs

        check_outputs(args)  # output paths first: a bad one costs nothing and leaves nothing behind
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
