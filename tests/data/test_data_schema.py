"""The event validator's integer columns against a plain reference: text that reads as a
non-negative 64-bit integer is that integer, anything else a rejected row, never an exception."""

from __future__ import annotations

import re

import pyarrow as pa
from hypothesis import given, settings
from hypothesis import strategies as st

from vaplan.data.schema import REQUIRED, normalize

INT64_MAX = 2**63 - 1
ROW = {"trial_id": "t1", "operator": "", "condition": "", "node": "S", "subtask": "", "mode": "fixed",
       "start": "0", "end": "1", "result": "retry", "next_node": ""}


def reference(text: str) -> int | None:
    """The value of an integer cell, or None for a rejected row."""
    m = re.fullmatch(r"[ \t\r\n]*\+?(\d+)[ \t\r\n]*", text)
    return int(m.group(1)) if m and int(m.group(1)) <= INT64_MAX else None


@settings(max_examples=60, deadline=None)
@given(st.lists(st.text(alphabet="+-0123456789 \t\r\nx", max_size=24)
                | st.sampled_from(["+3", " +07 ", "3\r", str(INT64_MAX), f"+{INT64_MAX + 1}", "0" * 30 + "5"]),
                min_size=1, max_size=8))
def test_trial_index_text_reads_as_the_reference_says(texts):
    columns = {c: pa.array([ROW[c]] * len(texts), pa.string()) for c in REQUIRED if c != "trial_index"}
    columns["trial_index"] = pa.array(texts, pa.string())
    table, rejects = normalize(columns)
    want = [reference(t) for t in texts]
    assert table.column("trial_index").to_pylist() == [v for v in want if v is not None]
    assert sorted(r.row for r in rejects) == [i + 1 for i, v in enumerate(want) if v is None]
