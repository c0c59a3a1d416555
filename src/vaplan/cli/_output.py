"""What every command shares for its output: checked output paths, JSON that is valid JSON, tables
that do not lose columns, text that rich does not reinterpret.

:func:`check_outputs` runs before any command does work (``vaplan.cli.main``): every output option
(``--plot``, ``-o/--output``, ``--out``) must be in an existing directory, must not be a directory
(unless the command writes one), a device or a FIFO, and must have an extension its writer supports
-- else one line naming the path, exit 2, and nothing written.
"""

from __future__ import annotations

import json
import math
import sys
from typing import Any

from vaplan._files import check_output
from vaplan._text import plain, plural

__all__ = ["IMAGE_EXTS", "check_outputs", "dumps", "print_json", "escape", "console", "add_wide", "print_table",
           "print_rows", "plain", "plural", "written"]

#: Image formats the plots can be written in (matplotlib's Agg, PDF, SVG and PS back ends).
IMAGE_EXTS = (".png", ".pdf", ".svg", ".svgz", ".jpg", ".jpeg", ".eps", ".ps", ".tif", ".tiff", ".webp")
#: Event tables (``trials export``, ``trials synth -o``).
EVENT_EXTS = (".csv", ".parquet", ".pq", ".jsonl", ".ndjson")
#: Task files (``fit -o``).
TASK_EXTS = (".yaml", ".yml", ".json")
HTML_EXTS = (".html", ".htm")


def _command(args) -> tuple[str, ...]:
    words = [getattr(args, "command", None)]
    for sub in ("trials_command", "experiment"):
        if getattr(args, sub, None):
            words.append(getattr(args, sub))
    return tuple(w for w in words if w)


def check_outputs(args) -> None:
    """Check the output options of a parsed command line (see the module docstring)."""
    cmd = _command(args)
    plot = getattr(args, "plot", None)
    if isinstance(plot, str):
        check_output(plot, exts=IMAGE_EXTS, place="--plot")
    out = getattr(args, "output", None)
    if isinstance(out, str):
        if cmd[:2] in (("trials", "export"), ("trials", "synth")):
            check_output(out, exts=None if getattr(args, "format", None) else EVENT_EXTS, place="--output")
        elif cmd[:1] == ("fit",):
            if getattr(args, "by", None):
                check_output(out, directory=True, place="--output")
            else:
                check_output(out, exts=TASK_EXTS, place="--output")
        else:
            check_output(out, place="--output")
    dest = getattr(args, "out", None)
    if isinstance(dest, str):
        if cmd[:1] == ("report",):
            check_output(dest, exts=HTML_EXTS, place="--out")
        elif cmd[:1] == ("experiment",):
            check_output(dest, directory=True, place="--out")
        else:
            check_output(dest, place="--out")


def _finite(obj: Any) -> Any:
    """``obj`` with every non-finite float replaced by ``None`` (JSON has no Infinity or NaN)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


def dumps(obj: Any, *, indent: int | None = 2) -> str:
    """Strict JSON: non-finite numbers become ``null``, never ``Infinity`` / ``NaN``."""
    try:
        return json.dumps(obj, indent=indent, allow_nan=False)
    except ValueError:
        return json.dumps(_finite(obj), indent=indent, allow_nan=False)


def print_json(obj: Any, *, indent: int | None = 2) -> None:
    """Print :func:`dumps` of ``obj`` to stdout."""
    sys.stdout.write(dumps(obj, indent=indent) + "\n")


def escape(text: Any) -> str:
    """``text`` safe to embed in rich markup (``[locate,grasp]`` stays text)."""
    from rich.markup import escape as _escape

    return _escape(str(text))


def console(*, wide: bool = False):
    """The rich console a command prints its text on (stdout).

    In a pipe, or with ``--wide``, nothing is wrapped or cut: lines and tables print at their
    natural width (``soft_wrap`` is set, which :func:`print_table` reads). On a terminal long lines
    wrap, a table too wide for it is split into column blocks, and a cell cut to fit ends in "…"
    (the command then says that ``--wide`` prints it in full).
    """
    from rich.console import Console

    con = Console(highlight=False)
    if wide or not con.is_terminal:
        con.soft_wrap = True
    return con


def add_wide(p) -> None:
    """The ``--wide`` option of every command that prints tables."""
    p.add_argument("--wide", action="store_true",
                   help="on a terminal too, print tables at their full width, nothing cut (in a pipe they always are)")


def print_table(console, make_table, n_columns: int) -> None:
    """Print a table of ``n_columns`` data columns without ever dropping one.

    ``make_table(lo, hi)`` builds a rich table of data columns ``lo..hi-1`` (plus any label
    columns). In a pipe or with ``--wide`` (``console.soft_wrap``) the whole table is printed at
    its natural width, without trailing blanks; on a terminal too narrow for it, it is printed as
    consecutive tables of as many columns as fit, each saying which columns it holds.
    """
    import io

    from rich.console import Console
    from rich.measure import Measurement

    if console.soft_wrap or not console.is_terminal:
        buf = io.StringIO()
        wide = Console(file=buf, width=100_000, highlight=False, color_system=None, force_terminal=False,
                       soft_wrap=False)
        wide.print(make_table(0, n_columns), crop=False)
        console.file.write("".join(line.rstrip() + "\n" for line in buf.getvalue().splitlines()))
        return

    def fits(lo, hi):
        wide = console.options.update_width(100_000)
        return Measurement.get(console, wide, make_table(lo, hi)).maximum <= console.width

    if n_columns == 0 or fits(0, n_columns):
        console.print(make_table(0, n_columns))
        return
    lo = 0
    while lo < n_columns:
        hi = lo + 1
        while hi < n_columns and fits(lo, hi + 1):
            hi += 1
        t = make_table(lo, hi)
        t.caption = f"columns {lo + 1}-{hi} of {n_columns}"
        console.print(t)
        lo = hi


def print_rows(console, title: str, header, rows, *, labels: int = 1, left=None) -> None:
    """A table of text cells through :func:`print_table`, its title on a line of its own.

    The first ``labels`` columns repeat in every column block, the others are split across blocks
    on a narrow terminal. ``header`` names the columns, ``rows`` holds the cells (printed as text,
    rich markup is not interpreted); the columns whose indices are in ``left`` (default: the label
    columns) are left-aligned, the others right-aligned.
    """
    from rich.table import Table
    from rich.text import Text

    header = list(header)
    left = set(range(labels)) if left is None else set(left)

    def make(lo, hi):
        t = Table()
        cols = list(range(labels)) + list(range(labels + lo, labels + hi))
        for c in cols:
            t.add_column(Text(header[c]), justify="left" if c in left else "right")
        for r in rows:
            t.add_row(*[Text(str(r[c])) for c in cols])
        return t

    console.print(Text(title))
    print_table(console, make, len(header) - labels)


def written(path, what: str = "") -> None:
    """Say on stderr that a file was written: ``<what> written to <path>`` (stdout stays the
    command's output, JSON with ``--json``)."""
    print(f"{what + ' ' if what else ''}written to {path}", file=sys.stderr)
