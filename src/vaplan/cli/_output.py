r"""What every command shares for its output: checked output paths, JSON that is valid JSON, tables
that do not lose columns, text that rich does not reinterpret, and text from files (task names and
ids, file names, trial fields) that cannot drive the terminal: :func:`printable` escapes control
characters (``\x1b[2J`` is printed as those eight characters, a newline in a file name as ``\n``).

:func:`check_outputs` runs before any command does work (``vaplan.cli.main``): every output option
(``--plot``, ``-o/--output``, ``--out``) must be in an existing directory, must not be a directory
(unless the command writes one), a device or a FIFO, and must have an extension its writer supports
-- else one line naming the path, exit 2, and nothing written.
"""

from __future__ import annotations

import re
import sys
from typing import Any

from vaplan._files import check_output
from vaplan._text import plain, plural

__all__ = ["IMAGE_EXTS", "check_outputs", "dumps", "print_json", "escape", "printable", "console", "add_wide",
           "print_table", "print_rows", "plain", "plural", "written"]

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


def dumps(obj: Any, *, indent: int | None = 2) -> str:
    """Strict JSON: non-finite numbers become ``null``, never ``Infinity`` / ``NaN``."""
    from vaplan._json import dumps as strict

    return strict(obj, indent=indent)


def print_json(obj: Any, *, indent: int | None = 2) -> None:
    """Print :func:`dumps` of ``obj`` to stdout."""
    sys.stdout.write(dumps(obj, indent=indent) + "\n")


#: Characters that move the cursor, clear the screen, end a line or reorder text on a terminal: C0
#: and C1 controls, DEL, the Unicode line and paragraph separators, the bidirectional overrides.
_CONTROL = re.compile("[\x00-\x1f\x7f-\x9f\u2028\u2029\u200e\u200f\u202a-\u202e\u2066-\u2069]")


def _escaped(m: re.Match) -> str:
    c = m.group()
    return {"\n": "\\n", "\r": "\\r", "\t": "\\t"}.get(c) or (f"\\x{ord(c):02x}" if ord(c) < 0x100 else f"\\u{ord(c):04x}")


def printable(text: Any) -> str:
    r"""``text`` with control characters escaped as Python writes them (``\x1b``, ``\n``,
    ``\u202e``): one line, and nothing a terminal would act on.

    >>> print(printable("a\x1b[2Jb\nc"))
    a\x1b[2Jb\nc
    """
    s = str(text)
    return _CONTROL.sub(_escaped, s) if _CONTROL.search(s) else s


def escape(text: Any) -> str:
    """``text`` safe to embed in rich markup (``[locate,grasp]`` stays text) and on a terminal
    (:func:`printable`)."""
    from rich.markup import escape as _escape

    return _escape(printable(text))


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
            t.add_row(*[Text(printable(r[c])) for c in cols])
        return t

    console.print(Text(printable(title)))
    print_table(console, make, len(header) - labels)


def written(path, what: str = "") -> None:
    """Say on stderr that a file was written: ``<what> written to <path>`` (stdout stays the
    command's output, JSON with ``--json``)."""
    print(printable(f"{what + ' ' if what else ''}written to {path}"), file=sys.stderr)
