"""Shared fixtures: paths to the bundled examples, service requirements, one PostgreSQL server.

Helpers for tests live in ``tests/support`` (``from support import require_module, wait_until``).
"""

from __future__ import annotations

import os
import pathlib

import pytest
from hypothesis import settings

import vaplan.sim  # noqa: F401 - sets MUJOCO_GL (offscreen rendering) before any test imports MuJoCo
from support import require
from support.postgres import ServerError, postgres_server

ROOT = pathlib.Path(__file__).resolve().parent.parent

# ``HYPOTHESIS_PROFILE=ci`` (what .ci/run sets): the same examples on every run, so a red CI is
# reproducible; the default profile draws new examples each run.
settings.register_profile("ci", derandomize=True, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))


@pytest.fixture(scope="session")
def examples_dir() -> pathlib.Path:
    return ROOT / "examples"


@pytest.fixture(scope="session")
def postgres_url():
    """The URL of one throwaway PostgreSQL server per test session (loopback, random port)."""
    try:
        with postgres_server() as url:
            require(url is not None, "PostgreSQL binaries (apt-get install postgresql)")
            yield url
    except ServerError as exc:
        pytest.fail(str(exc))


@pytest.fixture
def fresh_postgres(postgres_url):
    """``make(name)``: the URL of a new, empty database on the session's PostgreSQL server."""
    import psycopg

    def make(name: str) -> str:
        with psycopg.connect(postgres_url, autocommit=True) as c:
            c.execute(f"DROP DATABASE IF EXISTS {name}")
            c.execute(f"CREATE DATABASE {name}")
        return postgres_url.rsplit("/", 1)[0] + "/" + name

    return make
