"""Fixtures for the trial-data tests: small task files and a real PostgreSQL server on loopback."""

from __future__ import annotations

import os

import pytest
from data_pgserver import ServerError, postgres_server

import vaplan

CHAIN = """
format: vaplan/1
name: two-step chain
units: s
start: S
subtasks: {A: first step, B: second step}
nodes:
  S: {fixed: {cost: 1, next: [{to: a, p: 1}]}}
  a:
    subtask: A
    autonomous: {cost: 5, next: [{to: b, p: 0.7}], failure_cost: 20}
    manual: {cost: 8, next: [{to: b, p: 0.6, cost: 0.5}], failure_cost: 10}
  b:
    subtask: B
    autonomous: {cost: 3, next: [{to: G, p: 0.8}], failure_cost: 15}
    manual: {cost: 4, next: [{to: G, p: 0.5}, {to: c, p: 0.4}], failure_cost: 12}
  c: {fixed: {cost: 2, next: [{to: G, p: 0.9}], failure_cost: 5}}
  G: {goal: true}
"""


@pytest.fixture
def chain_task(tmp_path):
    path = tmp_path / "chain.yaml"
    path.write_text(CHAIN)
    return vaplan.load_task(path)


@pytest.fixture
def chain_path(tmp_path):
    path = tmp_path / "chain.yaml"
    path.write_text(CHAIN)
    return str(path)


@pytest.fixture(scope="session")
def postgres_url():
    """A throwaway PostgreSQL server (initdb in a temp dir, random port, 127.0.0.1 only)."""
    try:
        with postgres_server() as url:
            if url is None:
                if os.environ.get("VAPLAN_REQUIRE_SERVICES") == "1":
                    pytest.fail("PostgreSQL binaries not found and VAPLAN_REQUIRE_SERVICES=1")
                pytest.skip("PostgreSQL binaries not installed (apt-get install postgresql)")
            yield url
    except ServerError as exc:
        pytest.fail(str(exc))
