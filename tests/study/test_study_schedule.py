"""Counterbalancing and the schedule: Williams' balanced Latin square against a plain count of its
positions and carry-overs, and every operator's session laid out as the protocol says."""

from __future__ import annotations

from collections import Counter

from hypothesis import given
from hypothesis import strategies as st

from vaplan.study import balanced_latin_square, load_protocol, phase_order, schedule


@given(n=st.integers(1, 12))
def test_the_square_balances_positions_and_carry_over(n):
    rows = balanced_latin_square(n)
    assert len(rows) == (2 * n if n % 2 and n > 1 else n)
    for row in rows:
        assert sorted(row) == list(range(n))
    reps = len(rows) // n
    for pos in range(n):  # every condition in every position equally often
        assert Counter(r[pos] for r in rows) == dict.fromkeys(range(n), reps)
    follows = Counter((r[i], r[i + 1]) for r in rows for i in range(n - 1))
    if n > 1:  # every condition right after every other equally often
        assert follows == {(a, b): reps for a in range(n) for b in range(n) if a != b}


@given(seed=st.integers(0, 10**6), k=st.integers(1, 8))
def test_a_random_order_is_a_seeded_permutation(seed, k):
    items = tuple(f"p{i}" for i in range(k))
    a = phase_order(items, "random", operator_index=0, operator="op1", phase="data", seed=seed)
    assert sorted(a) == sorted(items)
    assert a == phase_order(items, "random", operator_index=5, operator="op1", phase="data", seed=seed)


def test_each_operator_gets_a_row_of_the_square(tiny):
    p = load_protocol(tiny)
    data = p.phase("data")
    firsts = [next(s.plan for s in schedule(p, op) if s.phase == "data") for op in p.operators]
    rows = balanced_latin_square(len(data.items))
    assert firsts == [data.items[rows[i][0]] for i in range(len(p.operators))]


def test_the_session_is_training_then_rounds_then_level_blocks(tiny):
    p = load_protocol(tiny)
    plans = p.phase("data").items
    for op in p.operators:
        ss = schedule(p, op)
        assert [s.seq for s in ss] == list(range(1, len(ss) + 1))
        assert len({s.trial_id for s in ss}) == len(ss) and all(s.trial_id.startswith(f"{op}-") for s in ss)
        assert [s.phase for s in ss] == ["training"] + ["data"] * len(plans) + ["validation"] * 4
        assert sorted(s.plan for s in ss if s.phase == "data") == sorted(plans)
        val = [s for s in ss if s.phase == "validation"]
        assert sorted({s.level for s in val}) == [0, 2]
        for lv in (0, 2):  # a level's trials are one block, numbered 1..V, the questionnaire after the last
            block = [s for s in val if s.level == lv]
            assert [s.trial_index for s in block] == [1, 2] and [s.last_of_block for s in block] == [False, True]
            assert block[1].seq == block[0].seq + 1
