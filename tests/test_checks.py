"""The shared argument checks: conversions, bounds, one message format."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from vaplan._checks import check_choice, check_int, check_level, check_number, check_probability
from vaplan.errors import InputError, PlanError


@given(st.integers(-10**6, 10**6), st.integers(-100, 100), st.integers(0, 200))
def test_check_int_accepts_exactly_the_range(v, low, span):
    high = low + span
    if low <= v <= high:
        assert check_int(v, "x", low=low, high=high) == v
        assert check_int(float(v), "x", low=low, high=high) == v
        assert check_int(np.int64(v), "x", low=low, high=high) == v
    else:
        with pytest.raises(InputError, match=rf"^x must be an integer in \[{low}, {high}\], got "):
            check_int(v, "x", low=low, high=high)


@pytest.mark.parametrize("bad", [True, False, 1.5, "3", math.nan, math.inf, None, [1]])
def test_check_int_refuses_non_integers(bad):
    with pytest.raises(InputError, match="must be an integer"):
        check_int(bad, "trials", low=1)


def test_check_int_none_error_class_and_place():
    assert check_int(None, "cap", low=0, allow_none=True) is None
    with pytest.raises(PlanError, match=r"^cap must be an integer >= 0 or None, got -1$"):
        check_int(-1, "cap", low=0, allow_none=True, error=PlanError)
    with pytest.raises(InputError) as err:
        check_int(0, "trials", low=1, place="--trials")
    assert str(err.value) == "--trials: trials must be an integer >= 1, got 0"


def test_check_level_message():
    assert check_level(7, 7, name="A_L") == 7
    with pytest.raises(InputError, match=r"^A_L must be an integer in \[0, 7\], got 9$"):
        check_level(9, 7, name="A_L")


@given(st.floats(allow_nan=True, allow_infinity=True))
def test_check_probability_is_the_open_unit_interval(p):
    if math.isfinite(p) and 0 < p <= 1:
        assert check_probability(p, "p") == p
    else:
        with pytest.raises(InputError, match=r"^p must be a number in \(0, 1\], got "):
            check_probability(p, "p")


def test_check_number_and_choice():
    assert check_number(0, "cost", low=0) == 0.0
    with pytest.raises(InputError, match=r"cost must be a number >= 0, got -1"):
        check_number(-1, "cost", low=0)
    with pytest.raises(InputError, match=r"x must be a number \(finite\), got inf"):
        check_number(math.inf, "x")
    assert check_choice("auto", "method", ["auto", "bellman"]) == "auto"
    with pytest.raises(InputError, match=r"did you mean 'bellman'\?"):
        check_choice("belman", "method", ["auto", "bellman"])


def test_source_place_and_long_values():
    with pytest.raises(InputError) as err:
        check_level(9, 7, source="pick.yaml", place="--level")
    assert str(err.value) == "pick.yaml: --level: level must be an integer in [0, 7], got 9"
    with pytest.raises(InputError) as err:
        check_int(10**60, "trials", high=10)
    assert str(err.value) == f"trials must be an integer <= 10, got {str(10**60)[:40]}... (61 characters)"
    with pytest.raises(InputError, match=r"got an integer of more than 4300 digits$"):
        check_int(10**5000, "trials", high=10)
    with pytest.raises(PlanError, match=r"^trials must be an integer >= 1, got 0$"):  # no place on a PlanError
        check_int(0, "trials", low=1, error=PlanError, place="--trials")


# -- probabilities at the API ------------------------------------------------------------------------
@given(st.floats(allow_nan=False, allow_infinity=True))
def test_clamp_probability_clips_into_the_unit_interval(x):
    from vaplan._checks import clamp_probability

    c = clamp_probability(x)
    assert 0.0 <= c <= 1.0 and (c == x or (x > 1 and c == 1.0) or (x < 0 and c == 0.0))


def test_clamp_probability_keeps_nan():
    from vaplan._checks import clamp_probability

    assert math.isnan(clamp_probability(math.nan))


def _api_probabilities(task):
    """Every success probability the planning API returns for ``task``."""
    import vaplan
    from vaplan.analysis import OnlinePlanner

    ladder = vaplan.levels(task)
    out = [lv.success_probability for lv in ladder.levels]
    out.append(vaplan.optimum(task).success_probability)
    res = vaplan.expected_cost(task, task.switchable)
    out.append(res.success_probability)
    out.extend(res.node_success.values())
    if task.multimode:  # the online planner plans over two modes: the modes plans instead
        out.append(vaplan.expected_cost(task, modes=dict(vaplan.optimum(task).modes)).success_probability)
    else:
        out.append(OnlinePlanner(task).optimum().success_probability)
    return out


def test_the_examples_report_probabilities_in_the_unit_interval(examples_dir):
    """The disinfection examples sum restart probabilities to 1.0000000000000004 in floating point;
    the API reports 1.0."""
    import vaplan

    for path in sorted(examples_dir.glob("*.yaml")):
        ps = _api_probabilities(vaplan.load_task(path))
        assert all(0.0 <= p <= 1.0 for p in ps), (path.name, max(ps))


@settings(deadline=None, max_examples=60)
@given(tasks_with_loops=st.data())
def test_random_tasks_report_probabilities_in_the_unit_interval(tasks_with_loops):
    from vaplan.testing import tasks

    task = tasks_with_loops.draw(tasks(loop_prob=0.3))
    ps = _api_probabilities(task)
    assert all(0.0 <= p <= 1.0 for p in ps), max(ps)


@given(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0.0, 1.0, -0.0])),
       st.booleans(), st.booleans())
@example(1.0, False, True)
@example(0.0, True, False)
def test_check_number_open_ends_against_a_plain_reference(x, low_open, high_open):
    ok = math.isfinite(x) and (x > 0 if low_open else x >= 0) and (x < 1 if high_open else x <= 1)
    text = f"{'(' if low_open else '['}0, 1{')' if high_open else ']'}"
    if ok:
        assert check_number(x, "f", low=0, high=1, low_open=low_open, high_open=high_open) == x
    else:
        with pytest.raises(InputError) as err:
            check_number(x, "f", low=0, high=1, low_open=low_open, high_open=high_open)
        assert str(err.value) == f"f must be a number in {text}, got {x}"
    if not (math.isfinite(x) and (x < 1 if high_open else x <= 1)):
        with pytest.raises(InputError, match=rf"^f must be a number {'<' if high_open else '<='} 1, got "):
            check_number(x, "f", high=1, high_open=high_open)


def test_reject_callable_and_the_nameless_form():
    import argparse

    from vaplan._checks import check_callable, problem, reject

    with pytest.raises(PlanError) as err:
        reject(None, "behaviours['P1']", "an (autonomous, manual) pair", error=PlanError)
    assert str(err.value) == "behaviours['P1'] must be an (autonomous, manual) pair, got None"
    with pytest.raises(InputError) as err:
        reject("out.csv", "", "a directory with --by", shown="a file", source="out.csv", place="-o")
    assert str(err.value) == "out.csv: -o: must be a directory with --by, got a file"
    assert (err.value.source, err.value.place) == ("out.csv", "-o")
    with pytest.raises(argparse.ArgumentTypeError, match=r"^must be a port number in \[0, 65535\], got 'x'$"):
        reject("x", "", "a port number in [0, 65535]", error=argparse.ArgumentTypeError)
    with pytest.raises(InputError, match=r"^--count: must be an integer >= 1, got 0$"):
        check_int(0, "", low=1, place="--count")
    assert check_callable(len, "fn") is len
    with pytest.raises(PlanError, match=r"^the manual module of 'P1' must be callable, got int$"):
        check_callable(3, "the manual module of 'P1'", error=PlanError)
    assert problem("x", "an integer", "'a'") == "x must be an integer, got 'a'"
