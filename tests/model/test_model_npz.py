"""The binary task format (vaplan.model._npz): round trips, and every hostile file a one-line error."""

from __future__ import annotations

import dataclasses
import io
import json
import pickle
import warnings
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vaplan
from vaplan.cli import main as _cli
from vaplan.engine import compile_task, expected_cost
from vaplan.errors import TaskFormatError
from vaplan.model import _fast, parse_task, write_task
from vaplan.model._arrays import LazyNodes
from vaplan.model._npz import MEMBERS, read_npz, write_npz
from vaplan.testing import random_task_dict

_FIELDS = ("mode_auto", "mode_man", "switch", "mode_cost", "mode_g0", "group_const", "group_o0", "out_to", "out_p",
           "fail_out")


def _same(a, b) -> None:
    """``b`` is ``a`` read back: the same task (but its source), the same compiled arrays."""
    assert dataclasses.replace(b, source=a.source) == a
    assert list(b.nodes) == list(a.nodes) and list(b.subtasks) == list(a.subtasks)
    assert dict(b.subtasks) == dict(a.subtasks)
    assert (b.name, b.start, b.units) == (a.name, a.start, a.units)
    assert b.topological_order == a.topological_order and b.cyclic == a.cyclic
    assert b.switchable == a.switchable and dict(b.fixed_subtasks) == dict(a.fixed_subtasks)
    assert b.reachable() == a.reachable()
    ca, cb = compile_task(a), compile_task(b)
    assert ca.ids == cb.ids and ca.start == cb.start and ca.cyclic == cb.cyclic
    for f in _FIELDS:
        x, y = getattr(ca, f), getattr(cb, f)
        assert x.dtype == y.dtype and np.array_equal(x, y), f


def main(argv: list[str]) -> int:
    """The CLI, its load warnings (unreachable nodes of random tasks) not raised as errors."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return _cli(argv)


def _load(path):
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        task = vaplan.load_task(path)
    return task, [str(w.message).split(": ", 1)[1] for w in rec]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 12), k=st.integers(1, 4),
       group_prob=st.sampled_from([0.0, 0.3]), loop_prob=st.sampled_from([0.0, 0.3]))
def test_round_trip_of_random_tasks(tmp_path, seed, n, k, group_prob, loop_prob):
    doc = random_task_dict(seed, n_nodes=n, n_subtasks=k, group_prob=group_prob, loop_prob=loop_prob)
    doc["units"] = "s"
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        task = parse_task(doc, source="t.yaml")
    slow_warnings = [str(w.message).split(": ", 1)[1] for w in rec]
    path = tmp_path / "t.vaplan.npz"
    write_task(task, path)
    back, back_warnings = _load(path)
    assert isinstance(back.nodes, LazyNodes)
    _same(task, back)
    assert back_warnings == slow_warnings
    for plan in ([], list(task.switchable)):
        x, y = expected_cost(task, plan), expected_cost(back, plan)
        assert x.expected_cost == y.expected_cost and x.nodes == y.nodes
    # written again from the arrays it was read into: the same bytes
    again = tmp_path / "again.vaplan.npz"
    write_task(back, again)
    assert again.read_bytes() == path.read_bytes()


def test_round_trip_of_the_fast_json_readers_task(tmp_path, monkeypatch):
    monkeypatch.setattr(_fast, "MIN_BYTES", 0)
    doc = random_task_dict(3, n_nodes=30, n_subtasks=4, group_prob=0.3, loop_prob=0.2)
    doc["subtasks"]["s0"] = "desc with\nnewline and unicode \u00e9"
    src = tmp_path / "t.json"
    src.write_text(json.dumps(doc))
    task = vaplan.load_task(src)
    out = tmp_path / "t.vaplan.npz"
    assert main(["convert", str(src), str(out)]) == 0
    _same(task, _load(out)[0])


def test_unusual_ids_survive(tmp_path):
    doc = random_task_dict(5, n_nodes=6, n_subtasks=2)
    ren = {nid: f"n\u00e9\n{i}" if i % 2 else f" {i}\t" for i, nid in enumerate(doc["nodes"])}
    text = json.dumps(doc)
    for old, new in sorted(ren.items(), key=lambda kv: -len(kv[0])):
        text = text.replace(f'"{old}"', json.dumps(new))
    task = vaplan.loads_task(text, fmt="json", warn=False)
    path = tmp_path / "u.vaplan.npz"
    write_task(task, path)
    _same(task, read_npz(path, warn=False))


def test_annotations_are_refused_and_nothing_is_written(tmp_path, capsys):
    doc = random_task_dict(2, n_nodes=5, n_subtasks=2)
    mode = next(n for n in doc["nodes"].values() if "autonomous" in n)["autonomous"]
    mode["next"][0]["p_ci"] = [0.1, 0.9]
    src = tmp_path / "a.json"
    src.write_text(json.dumps(doc))
    out = tmp_path / "t.vaplan.npz"
    rc = main(["convert", str(src), str(out)])
    assert rc == 2 and not out.exists() and sorted(tmp_path.iterdir()) == [src]
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "annotations" in err and "JSON or YAML" in err


def test_convert_to_json_and_yaml_and_back(tmp_path):
    src = tmp_path / "t.vaplan.npz"
    task = parse_task(random_task_dict(8, n_nodes=10, n_subtasks=3, loop_prob=0.3), warn=False)
    write_task(task, src)
    for ext in (".json", ".yaml"):
        out = tmp_path / f"t{ext}"
        assert main(["convert", str(src), str(out)]) == 0
        _same(task, _load(out)[0])


# -- hostile files ----------------------------------------------------------------------------------
def _good(tmp_path):
    task = parse_task(random_task_dict(11, n_nodes=8, n_subtasks=3, group_prob=0.3, loop_prob=0.2), warn=False)
    path = tmp_path / "good.vaplan.npz"
    write_npz(task, path)
    with np.load(path, allow_pickle=False) as z:
        members = {k: z[k] for k in z.files}
    return task, path, members


def _write(path, members, *, compressed=False):
    with open(path, "wb") as fh:
        (np.savez_compressed if compressed else np.savez)(fh, **members)


def _refused(path, *fragments):
    with pytest.raises(TaskFormatError) as exc:
        read_npz(path, warn=False)
    msg = str(exc.value)
    assert "\n" not in msg and str(path) in msg, msg
    for f in fragments:
        assert f in msg, msg
    return msg


def _blob(strings):
    return (np.frombuffer("".join(strings).encode(), np.uint8),
            np.cumsum([len(x.encode()) for x in strings]).astype(np.int64))


def _meta(members, **change):
    meta = json.loads(members["meta"].tobytes())
    meta.update(change)
    return np.frombuffer(json.dumps(meta).encode(), np.uint8)


@pytest.mark.parametrize("case", [
    "wrong-dtype", "object-array", "two-dimensional", "missing", "extra", "compressed", "kind", "offsets-fall",
    "offsets-total", "outcome-to", "failure-to", "mode-index", "subtask-index", "meta-format", "meta-layout",
    "meta-start", "meta-not-json", "empty-id", "bad-utf8", "duplicate-node", "duplicate-subtask", "p", "cost-nan",
    "group-sum", "length", "modes-of-goal", "next-with-two-groups",
])
def test_hostile_members_are_one_line_errors(tmp_path, case):
    task, _, m = _good(tmp_path)
    m = dict(m)
    expect: tuple[str, ...] = ()
    first_out = int(m["group_outcomes"][1] - 1) if m["group_outcomes"][1] > 0 else 0
    if case == "wrong-dtype":
        m["outcome_p"] = m["outcome_p"].astype(np.float32)
        expect = ("outcome_p", "float64", "float32")
    elif case == "object-array":
        m["mode_cost"] = np.array([1.0, "x"], dtype=object)
        expect = ("mode_cost", "object")
    elif case == "two-dimensional":
        m["outcome_to"] = m["outcome_to"].reshape(1, -1)
        expect = ("outcome_to", "one-dimensional")
    elif case == "missing":
        del m["outcome_cost"]
        expect = ("outcome_cost", "missing")
    elif case == "extra":
        m["payload"] = np.zeros(3)
        expect = ("payload", "not a member")
    elif case == "kind":
        m["node_kind"] = m["node_kind"].copy()
        m["node_kind"][0] = 7
        expect = ("node_kind", "7")
    elif case == "offsets-fall":
        x = m["group_outcomes"].copy()
        x[1], x[2] = x[2], x[1] - 1
        m["group_outcomes"] = x
        expect = ("group_outcomes",)
    elif case == "offsets-total":
        m["mode_groups"] = m["mode_groups"][:-1]
        expect = ("mode_groups",)
    elif case == "outcome-to":
        m["outcome_to"] = m["outcome_to"].copy()
        m["outcome_to"][0] = 10**12
        expect = ("outcome_to", "index below")
    elif case == "failure-to":
        m["group_failure_to"] = m["group_failure_to"].copy()
        m["group_failure_to"][0] = -5
        expect = ("group_failure_to",)
    elif case == "mode-index":
        d = int(np.flatnonzero(m["node_autonomous"] >= 0)[0])
        m["node_autonomous"] = m["node_autonomous"].copy()
        m["node_autonomous"][d] = 10**6
        expect = ("node_autonomous",)
    elif case == "subtask-index":
        d = int(np.flatnonzero(m["node_subtask"] >= 0)[0])
        m["node_subtask"] = m["node_subtask"].copy()
        m["node_subtask"][d] = 99
        expect = ("node_subtask", "99")
    elif case == "meta-format":
        m["meta"] = _meta(m, format="vaplan/2")
        expect = ("meta", "vaplan/1")
    elif case == "meta-layout":
        m["meta"] = _meta(m, layout="vaplan.npz/9")
        expect = ("meta", "layout")
    elif case == "meta-start":
        m["meta"] = _meta(m, start=len(m["node_kind"]))
        expect = ("meta", "start")
    elif case == "meta-not-json":
        m["meta"] = np.frombuffer(b"\xff{", np.uint8)
        expect = ("meta", "JSON")
    elif case == "empty-id":
        m["node_ids_end"] = m["node_ids_end"].copy()
        m["node_ids_end"][1] = m["node_ids_end"][0]
        expect = ("node_ids", "empty")
    elif case == "bad-utf8":
        m["node_ids"] = m["node_ids"].copy()
        m["node_ids"][0] = 0xFF
        expect = ("node_ids", "UTF-8")
    elif case in ("duplicate-node", "duplicate-subtask"):
        key, member = ("nodes", "node_ids") if case == "duplicate-node" else ("subtasks", "subtask_ids")
        ids = list(getattr(task, key))
        m[member], m[f"{member}_end"] = _blob([ids[0], ids[0], *ids[2:]])
        expect = (f"{key}.{ids[0]}", "duplicate key")
    elif case == "p":
        m["outcome_p"] = m["outcome_p"].copy()
        m["outcome_p"][first_out] = 1.5
        expect = (".next[", "].p", "must be in (0, 1], got 1.5")
    elif case == "cost-nan":
        m["mode_cost"] = m["mode_cost"].copy()
        m["mode_cost"][0] = np.nan
        expect = (".cost", "must be a finite number")
    elif case == "group-sum":
        g = int(np.flatnonzero(np.diff(m["group_outcomes"]) >= 2)[0])
        m["outcome_p"] = m["outcome_p"].copy()
        m["outcome_p"][m["group_outcomes"][g]:m["group_outcomes"][g + 1]] = 0.9
        expect = ("probabilities sum to", "over 1")
    elif case == "length":
        m["node_manual"] = m["node_manual"][:-1]
        expect = ("node_manual",)
    elif case == "modes-of-goal":
        g = int(np.flatnonzero(m["node_kind"] == 0)[0])
        m["node_kind"] = m["node_kind"].copy()
        m["node_kind"][g] = 1
        expect = ("node_modes",)
    elif case == "next-with-two-groups":
        m["mode_grouped"] = np.zeros_like(m["mode_grouped"])
        if (np.diff(m["mode_groups"]) > 1).any():
            expect = ("mode_groups", "exactly one group")
        else:
            pytest.skip("no grouped mode in this task")  # pragma: no cover - seed 11 has one
    path = tmp_path / f"{case}.vaplan.npz"
    _write(path, m, compressed=case == "compressed")
    if case == "compressed":
        expect = ("uncompressed",)
    _refused(path, *expect)


def _replace_member(good, bad, name: str, data: bytes) -> None:
    """Copy the archive ``good`` to ``bad`` with member ``name`` holding ``data``."""
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(bad, "w") as dst:
        for info in src.infolist():
            dst.writestr(info.filename, data if info.filename == name else src.read(info))


def test_a_pickle_inside_is_never_unpickled(tmp_path):
    _, good, _ = _good(tmp_path)
    marker = tmp_path / "pwned"

    class Boom:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.array([Boom()], dtype=object), allow_pickle=True)
    assert pickle.PROTO in buf.getvalue()
    bad = tmp_path / "pickle.vaplan.npz"
    _replace_member(good, bad, "mode_cost.npy", buf.getvalue())
    _refused(bad, "mode_cost", "object")
    assert not marker.exists()


def test_a_header_claiming_a_huge_array_is_refused_before_allocating(tmp_path):
    _, good, _ = _good(tmp_path)
    with zipfile.ZipFile(good) as z:
        data = z.read("outcome_p.npy")
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False, "shape": (10**15,)})
    bad = tmp_path / "huge.vaplan.npz"
    _replace_member(good, bad, "outcome_p.npy", buf.getvalue() + data[len(buf.getvalue()):])
    _refused(bad, "outcome_p", "header says")


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_damaged_files_load_or_fail_in_one_line(tmp_path, data):
    _, good, _ = _good(tmp_path)
    raw = bytearray(good.read_bytes())
    for _ in range(data.draw(st.integers(1, 6))):
        what = data.draw(st.sampled_from(["flip", "cut", "zero"]))
        if what == "cut":
            del raw[data.draw(st.integers(0, len(raw) - 1)):]
            if not raw:
                break
        else:
            i = data.draw(st.integers(0, len(raw) - 1))
            raw[i] = 0 if what == "zero" else raw[i] ^ (1 << data.draw(st.integers(0, 7)))
    path = tmp_path / "damaged.vaplan.npz"
    path.write_bytes(bytes(raw))
    try:
        read_npz(path, warn=False)
    except TaskFormatError as exc:
        assert "\n" not in str(exc)


def test_not_a_zip_and_not_a_file(tmp_path, capsys):
    p = tmp_path / "x.vaplan.npz"
    p.write_bytes(b"hello")
    _refused(p, "not a readable .vaplan.npz")
    assert main(["check", str(p)]) == 2
    assert main(["levels", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2


def test_members_are_the_documented_ones(tmp_path):
    _, path, members = _good(tmp_path)
    assert set(members) == set(MEMBERS)
    for name, arr in members.items():
        assert arr.dtype == MEMBERS[name] and arr.ndim == 1
