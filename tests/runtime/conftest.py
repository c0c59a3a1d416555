"""Runtime test fixtures: the trial-data tests' throwaway PostgreSQL server (tests/data/data_pgserver.py)."""

from __future__ import annotations

import os
import pathlib
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "data"))
from data_pgserver import ServerError, postgres_server  # noqa: E402


@pytest.fixture(scope="session")
def runtime_postgres():
    """``make(name)``: the URL of a new, empty database on a throwaway PostgreSQL server."""
    try:
        with postgres_server() as url:
            if url is None:
                if os.environ.get("VAPLAN_REQUIRE_SERVICES") == "1":
                    pytest.fail("PostgreSQL binaries not found and VAPLAN_REQUIRE_SERVICES=1")
                pytest.skip("PostgreSQL binaries not installed (apt-get install postgresql)")
            import psycopg

            def make(name: str) -> str:
                with psycopg.connect(url, autocommit=True) as c:
                    c.execute(f"DROP DATABASE IF EXISTS {name}")
                    c.execute(f"CREATE DATABASE {name}")
                return url.rsplit("/", 1)[0] + "/" + name

            yield make
    except ServerError as exc:
        pytest.fail(str(exc))
