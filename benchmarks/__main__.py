"""Run every benchmark module and print one table of medians and ratios.

``python -m benchmarks`` runs all ``bench_*.py``; ``python -m benchmarks core data`` only those named.
Rows are also written to ``bench-results/results.json`` (gitignored). The machine is shared and
noisy: every row reports a median over repeats, and ratios are against a baseline measured in the
same run.
"""

from __future__ import annotations

import importlib
import json
import pathlib
import sys
import time
import traceback

from rich.console import Console
from rich.table import Table

HERE = pathlib.Path(__file__).resolve().parent


def main(argv: list[str]) -> int:
    names = sorted(p.stem for p in HERE.glob("bench_*.py"))
    if argv:
        wanted = {a if a.startswith("bench_") else f"bench_{a}" for a in argv}
        names = [n for n in names if n in wanted]
    con = Console()
    rows: list[dict] = []
    failed = []
    for name in names:
        con.rule(f"[bold]{name}")
        t0 = time.perf_counter()
        try:
            mod = importlib.import_module(f"benchmarks.{name}")
            got = mod.run()
        except Exception:  # a broken benchmark must not hide the others
            con.print(traceback.format_exc())
            failed.append(name)
            continue
        for r in got:
            r.setdefault("module", name)
        rows.extend(got)
        con.print(f"{name}: {len(got)} rows in {time.perf_counter() - t0:.0f} s")
    table = Table(title="vaplan benchmarks (medians)", title_justify="left")
    for col in ("benchmark", "median_s", "target", "baseline", "ratio", "note"):
        table.add_column(col, overflow="fold")
    for r in rows:
        ratio = r.get("ratio")
        table.add_row(str(r.get("benchmark")), f"{r.get('median_s', float('nan')):.4g}", str(r.get("target") or ""),
                      str(r.get("baseline") or ""), "" if ratio is None else f"{ratio:.3g}", str(r.get("note") or ""))
    con.print(table)
    out = HERE.parent / "bench-results"
    out.mkdir(exist_ok=True)
    (out / "results.json").write_text(json.dumps(rows, indent=1, default=str))
    if failed:
        con.print(f"[red]failed: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
