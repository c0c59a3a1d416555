"""Test support shared by the whole suite: requirement checks, polling, services.

- :func:`require` / :func:`require_module`: skip when a service or module is missing on a developer's
  machine, fail in CI (``VAPLAN_REQUIRE_SERVICES=1``), where every test must run. They are the only
  place that decides skip or fail: a test (or a module, at import) calls one of them, never
  ``pytest.skip``, ``importorskip`` or ``skipif`` itself.
- :func:`wait_until`: poll a condition with a deadline (for tests that drive real processes).
- :mod:`support.thesis`: random tasks with failures that go somewhere and a plain thesis-reading
  evaluator.
- :mod:`support.postgres`: one throwaway PostgreSQL server on loopback (the ``postgres_url`` and
  ``fresh_postgres`` fixtures of ``tests/conftest.py``).
"""

from __future__ import annotations

import importlib
import os
import time
from collections.abc import Callable
from types import ModuleType
from typing import TypeVar

import pytest

__all__ = ["in_ci", "require", "require_module", "wait_until"]

T = TypeVar("T")


def in_ci() -> bool:
    """Whether missing services must fail rather than skip (``VAPLAN_REQUIRE_SERVICES=1``)."""
    return os.environ.get("VAPLAN_REQUIRE_SERVICES") == "1"


def require(available: bool, what: str) -> None:
    """Skip when ``what`` is missing locally; fail in CI. Works in a test, a fixture or at module level."""
    if available:
        return
    if in_ci():
        pytest.fail(f"{what} is required in CI but not available", pytrace=False)
    pytest.skip(f"{what} not available", allow_module_level=True)


def require_module(name: str, *, hint: str | None = None) -> ModuleType:
    """Import ``name`` or skip (locally) / fail (CI): the suite's replacement for ``importorskip``."""
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        what = f"Python module {name!r} ({hint or exc})"
        if in_ci():
            pytest.fail(f"{what} is required in CI but not importable", pytrace=False)
        pytest.skip(f"{what} not importable", allow_module_level=True)
        raise  # unreachable: skip raises


def wait_until(
    condition: Callable[[], T], *, timeout: float = 10.0, interval: float = 0.02, what: str = "condition"
) -> T:
    """Poll ``condition()`` until it returns a truthy value (returned) or fail after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() >= deadline:
            pytest.fail(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(interval)
