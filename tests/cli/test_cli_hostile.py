"""Output files and server start-up under hostile or unlucky conditions: an output path ending in
``/``, a write that fails half way (a file-size limit, as a full disk would), file names at the
file-system limit, a replaced file's permissions, an empty ``VAPLAN_TOKEN``, a port in use, ``vap``
on a task that is not a chain. One line, exit 2, nothing written."""

from __future__ import annotations

import os
import socket
import stat
import subprocess
import sys

import pytest

from vaplan.cli import main

PICK = os.path.join(os.path.dirname(__file__), "..", "..", "examples", "pick_and_place_vap.yaml")
CLUTTERED = os.path.join(os.path.dirname(__file__), "..", "..", "examples", "bin_picking_cluttered.yaml")

#: Runs the CLI under a file-size limit (the kernel refuses writes past it, as a full disk would).
LIMITED = """\
import resource, runpy, signal, sys
limit = int(sys.argv[1])
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
sys.argv = ["vaplan", *sys.argv[2:]]
runpy.run_module("vaplan", run_name="__main__")
"""


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def one_line(code, err, needle):
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vaplan: error: ") and needle in lines[0], err


@pytest.fixture
def store(tmp_path, capsys):
    """A trial store of 2,000 synthetic trials of the pick-and-place chain."""
    db = tmp_path / "s.db"
    assert main(["trials", "synth", PICK, "--trials", "2000", "--store", str(db)]) == 0
    capsys.readouterr()
    return db


def test_an_output_ending_in_a_slash_is_refused_before_any_work(capsys, tmp_path, store):
    for argv in (["trials", "export", "--store", store, "-o", f"{tmp_path}/x.csv/"],
                 ["trials", "export", "--store", store, "--format", "csv", "-o", f"{tmp_path}/new/"],
                 ["levels", PICK, "--plot", f"{tmp_path}/c.png/"],
                 ["fit", PICK, "--store", store, "-o", f"{tmp_path}/f.yaml/"]):
        code, out, err = run(capsys, *argv)
        one_line(code, err, "ends with '/'")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.db"]


@pytest.mark.parametrize("argv", [
    ["trials", "export", "--store", "{store}", "-o", "{out}/events.csv"],
    ["trials", "export", "--store", "{store}", "-o", "{out}/events.jsonl"],
    ["trials", "synth", PICK, "--trials", "2000", "-o", "{out}/synth.parquet"],
])
def test_a_write_that_fails_half_way_is_one_line_and_leaves_nothing(tmp_path, store, argv):
    out = tmp_path / "out"
    out.mkdir()
    args = [a.format(store=store, out=out) for a in argv]
    p = subprocess.run([sys.executable, "-c", LIMITED, str(1 << 30), *args],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr  # the same command under a roomy limit
    os.unlink(args[-1])
    # 64 KiB: the store opens (its shared-memory file is 32 KiB), the output does not fit
    p = subprocess.run([sys.executable, "-c", LIMITED, str(64 << 10), *args], capture_output=True, text=True,
                       timeout=300)
    one_line(p.returncode, p.stderr, "cannot write: File too large")
    assert os.path.basename(args[-1]) in p.stderr
    assert list(out.iterdir()) == []  # neither the target nor a temporary file


@pytest.mark.parametrize("name", [
    "a" * 100 + "." + "b" * 141,            # 242 characters, a long "extension"
    "é" * 60 + "." + "c" * 120,             # 241 bytes in UTF-8
    "€" * 80 + ".c",                        # 242 bytes in UTF-8, three per character
    "d" * 250 + ".csv",                     # 254: one below the limit
], ids=["long-extension", "two-byte-characters", "three-byte-characters", "254-bytes"])
def test_names_at_the_file_system_limit_are_written(capsys, tmp_path, store, name):
    assert len(os.fsencode(name)) <= 255
    code, out, err = run(capsys, "trials", "export", "--store", store, "--format", "csv", "-o", tmp_path / name)
    assert code == 0, err
    assert (tmp_path / name).stat().st_size > 1000
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["s.db", name])


def test_a_replaced_file_keeps_its_permissions(capsys, tmp_path, store):
    for name, argv in (("e.csv", ["trials", "export", "--store", store, "-o"]),
                       ("f.yaml", ["fit", PICK, "--store", store, "-o"])):
        target = tmp_path / name
        target.write_text("old\n")
        os.chmod(target, 0o600)
        code, out, err = run(capsys, *argv, target)
        assert code == 0, err
        assert stat.S_IMODE(target.stat().st_mode) == 0o600 and target.read_text() != "old\n"
        os.chmod(target, 0o640)
        assert run(capsys, *argv, target)[0] == 0
        assert stat.S_IMODE(target.stat().st_mode) == 0o640


def test_vap_on_a_task_that_is_not_a_chain_points_to_levels(capsys):
    code, out, err = run(capsys, "vap", CLUTTERED)
    one_line(code, err, "VAP needs a chain")
    assert "vaplan levels" in err and "bin_picking_cluttered.yaml: nodes." in err


def _serve(*argv, env=None):
    return subprocess.run([sys.executable, "-m", "vaplan", "serve", *argv], capture_output=True, text=True,
                          timeout=120, env={**os.environ, **(env or {})})


def test_an_empty_token_in_the_environment_is_refused_like_an_empty_flag():
    for env, argv, place in (({"VAPLAN_TOKEN": ""}, [], "VAPLAN_TOKEN"), ({}, ["--token", ""], "--token"),
                             ({"VAPLAN_TOKEN": "  "}, [], "VAPLAN_TOKEN")):
        p = _serve("--port", "0", *argv, env=env)
        one_line(p.returncode, p.stderr, f"{place}: the token must not be empty")


def test_a_port_in_use_is_one_line():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        p = _serve("--port", str(port))
    one_line(p.returncode, p.stderr, f"127.0.0.1:{port}: cannot listen: address already in use")
    assert "ERROR" not in p.stderr and "Errno" not in p.stderr
