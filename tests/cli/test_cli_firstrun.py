"""The first-run notice: said when numba compiles (a cache miss), silent when nothing compiles, and
never on a pipe."""

from __future__ import annotations

import io
import time

import numba

from vaplan.cli._firstrun import MESSAGE, compile_notice


def _fresh():
    @numba.njit(cache=False)
    def add(x):
        return x + 1

    return add


def test_a_compile_is_announced_once():
    out = io.StringIO()
    add, mul = _fresh(), _fresh()
    with compile_notice(out, enabled=True):
        time.sleep(0.2)  # the watcher finds numba imported
        add(1)
        mul(2.0)
    assert out.getvalue() == MESSAGE + "\n"


def test_nothing_compiled_nothing_said():
    add = _fresh()
    add(1)
    out = io.StringIO()
    with compile_notice(out, enabled=True):
        time.sleep(0.2)
        add(2)  # compiled already
    assert out.getvalue() == ""


def test_silent_off_a_terminal():
    out = io.StringIO()  # not a terminal
    with compile_notice(out):
        time.sleep(0.2)
        _fresh()(1)
    assert out.getvalue() == ""
