"""Every command that writes a file says where ("... written to X" on stderr, so stdout stays its
output), and an output directory may be new, parents included."""

from __future__ import annotations

import pytest

from vaplan.cli import build_parser, main
from vaplan.cli._output import check_outputs
from vaplan.errors import InputError


def _err(capsys, *argv) -> str:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert code == 0, err
    return err


def test_file_writers_say_written_to(capsys, tmp_path, examples_dir):
    task = examples_dir / "disinfection.yaml"
    store, log = tmp_path / "s.db", tmp_path / "log.csv"
    cases = [
        (("trials", "synth", task, "--trials", 6, "--levels", "all", "-o", log, "--store", store), [log, store]),
        (("trials", "export", "--store", store, "-o", tmp_path / "e.csv"), [tmp_path / "e.csv"]),
        (("trials", "import", log, "--store", tmp_path / "s2.db"), [tmp_path / "s2.db"]),
        (("fit", task, "--store", store, "-o", tmp_path / "f.yaml"), [tmp_path / "f.yaml"]),
        (("fit", task, "--store", store, "--by", "level", "-o", tmp_path / "new" / "by"),
         [tmp_path / "new" / "by" / "0.yaml"]),
        (("compare", task, "--store", store, "--plot", tmp_path / "c.png"), [tmp_path / "c.png"]),
        (("levels", task, "--plot", tmp_path / "l.png"), [tmp_path / "l.png"]),
        (("levels", task, "--plot", tmp_path / "j.png", "--json"), [tmp_path / "j.png"]),
        (("export", task, "--to", "prism", "-o", tmp_path / "t.prism"), [tmp_path / "t.prism"]),
        (("sensitivity", task, "--plot", tmp_path / "t.png"), [tmp_path / "t.png"]),
        (("diagnostics", task, "--plot", tmp_path / "d.png"), [tmp_path / "d.png"]),
        (("simulate", task, "--level", 1, "--trials", 5, "--store", tmp_path / "sim.db", "--quiet"),
         [tmp_path / "sim.db"]),
    ]
    for argv, paths in cases:
        err = _err(capsys, *argv)
        for p in paths:
            assert p.exists(), argv
            assert f"written to {p}" in err, (argv, err)


def test_an_output_directory_is_created_with_its_parents(tmp_path):
    deep = tmp_path / "runs" / "new" / "u"
    args = build_parser().parse_args(["experiment", "bin-picking", "--condition", "uncluttered", "--out", str(deep)])
    check_outputs(args)  # accepted: the experiment creates it, parents included
    (tmp_path / "afile").write_text("x")
    args = build_parser().parse_args(["experiment", "disinfection", "--out", str(tmp_path / "afile" / "u")])
    with pytest.raises(InputError, match="is not a directory"):
        check_outputs(args)
    args = build_parser().parse_args(["levels", "t.yaml", "--plot", str(tmp_path / "missing" / "c.png")])
    with pytest.raises(InputError, match="does not exist"):  # a file's directory must exist
        check_outputs(args)
