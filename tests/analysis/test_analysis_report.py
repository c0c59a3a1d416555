"""vaplan report: one self-contained HTML page with the figures embedded and written beside it."""

from __future__ import annotations

import base64
import html.parser
import pathlib

import vaplan
from vaplan.analysis.report import STEPS, write_report
from vaplan.cli import main

EXAMPLES = pathlib.Path(vaplan.__file__).parent / "examples"


class _Page(html.parser.HTMLParser):
    def __init__(self):
        super().__init__()
        self.imgs, self.links, self.h2, self.tables, self._cell, self._in_h2 = [], [], [], [], None, False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.imgs.append(a.get("src", ""))
        if tag in ("link", "script") or (tag == "a" and "href" in a):
            self.links.append(a)
        if tag == "h2":
            self._in_h2 = True
            self.h2.append("")
        if tag == "table":
            self.tables.append([])
        if tag == "tr" and self.tables:
            self.tables[-1].append([])
        if tag in ("td", "th"):
            self._cell = ""

    def handle_endtag(self, tag):
        if tag == "h2":
            self._in_h2 = False
        if tag in ("td", "th") and self._cell is not None:
            self.tables[-1][-1].append(self._cell.strip())
            self._cell = None

    def handle_data(self, data):
        if self._in_h2:
            self.h2[-1] += data
        if self._cell is not None:
            self._cell += data


def test_report_with_store_is_self_contained(tmp_path, capsys):
    from vaplan.data import open_store, synth

    task = vaplan.load_task(EXAMPLES / "disinfection.yaml")
    db = tmp_path / "trials.db"
    s = open_store(db)
    s.add_table(synth(task, trials=150, operators=3, skill_sd=0.3, seed=4))
    s.close()
    out = tmp_path / "report.html"
    assert main(["report", str(EXAMPLES / "disinfection.yaml"), "--store", str(db), "--out", str(out),
                 "--samples", "200"]) == 0
    printed = capsys.readouterr().out.split()
    assert printed[0] == str(out) and len(printed) == 4
    page = _Page()
    page.feed(out.read_text())
    assert not page.links  # nothing fetched from elsewhere
    assert len(page.imgs) == 3 and all(src.startswith("data:image/png;base64,") for src in page.imgs)
    for src, png in zip(page.imgs, sorted(tmp_path.glob("report_*.png"), key=lambda p: printed.index(str(p))),
                        strict=True):
        assert base64.b64decode(src.split(",", 1)[1]) == png.read_bytes()
    assert any("autonomy levels" in h for h in page.h2) and any("Per-operator" in h for h in page.h2)
    assert any("diagnostics" in h for h in page.h2) and any("Sensitivity" in h for h in page.h2)
    # the level table: one row per level, E(start) as vaplan.levels says
    levels = vaplan.levels(task)
    lt = page.tables[0]
    assert len(lt) == 1 + len(levels.levels)
    col = lt[0].index("E(start) (s)")
    for row, level in zip(lt[1:], levels.levels, strict=True):
        assert float(row[col]) == float(f"{level.expected_cost:.4g}")
    # per-operator plans: one row per operator in the store
    ops = page.tables[-1]
    assert [r[0] for r in ops[1:]] == ["op1", "op2", "op3"]


def test_report_api_progress_and_no_store(tmp_path):
    seen = []
    res = write_report(vaplan.load_task(EXAMPLES / "disinfection_low_performer.yaml"), tmp_path / "r.html",
                       samples=100, progress=seen.append)
    assert tuple(seen) == STEPS
    text = pathlib.Path(res.html).read_text()
    assert "Per-operator" not in text and "Table 5.5" in text and "Table 5.6" in text
    assert all(pathlib.Path(p).exists() for p in res.images)


def test_report_cli_errors(tmp_path, capsys):
    assert main(["report", str(EXAMPLES / "disinfection.yaml"), "--out", str(tmp_path / "nodir" / "r.html")]) == 2
    assert "nodir" in capsys.readouterr().err
    assert main(["report", str(EXAMPLES / "disinfection.yaml"), "--out", str(tmp_path / "r.html"),
                 "--store", str(tmp_path / "missing.db")]) == 2
    err = capsys.readouterr().err
    assert "missing.db" in err and len(err.strip().splitlines()) == 1
