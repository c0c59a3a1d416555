"""Shared fixtures: paths to the bundled examples, service requirements."""

from __future__ import annotations

import os
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def examples_dir() -> pathlib.Path:
    return ROOT / "examples"


def require_service(available: bool, what: str) -> None:
    """Skip when a service is missing locally; fail in CI (VAPLAN_REQUIRE_SERVICES=1)."""
    if available:
        return
    if os.environ.get("VAPLAN_REQUIRE_SERVICES") == "1":
        pytest.fail(f"{what} is required in CI but not available")
    pytest.skip(f"{what} not available")
