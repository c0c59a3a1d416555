"""The ``vaplan`` command line: argument parsing and output formatting only.

Each command group lives in its own module exposing ``register(subparsers)``; a command's handler
takes the parsed ``argparse.Namespace`` and returns an exit code. ``VaplanError`` becomes one line on
stderr and exit 2; anything else is a bug (exit 1, traceback kept for the report).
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
    return parser


def _show_warning(message, category, filename, lineno, file=None, line=None):
    if issubclass(category, VaplanWarning):
        print(f"warning: {message}", file=sys.stderr)
    else:  # pragma: no cover
        print(warnings.formatwarning(message, category, filename, lineno, line), file=sys.stderr, end="")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``vaplan`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    warnings.showwarning = _show_warning
    try:
        code = args.handler(args)
    except VaplanError as exc:
        print(f"vaplan: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # pragma: no cover - e.g. `vaplan ... | head`
        return 0
    return int(code or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
