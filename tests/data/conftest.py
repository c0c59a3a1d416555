"""Fixtures for the trial-data tests: small task files and a real PostgreSQL server on loopback."""

from __future__ import annotations

import glob
import os
import shutil
import socket
import subprocess
import tempfile
import time

import pytest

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


def _pg_bin() -> str | None:
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))
    if found:
        return os.path.dirname(found[-1])
    exe = shutil.which("initdb")
    return os.path.dirname(exe) if exe else None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="session")
def postgres_url():
    """Start a throwaway PostgreSQL server (initdb in a temp dir, random port, 127.0.0.1 only)."""
    bindir = _pg_bin()
    if bindir is None:
        if os.environ.get("VAPLAN_REQUIRE_SERVICES") == "1":
            pytest.fail("PostgreSQL binaries not found and VAPLAN_REQUIRE_SERVICES=1")
        pytest.skip("PostgreSQL binaries not installed (apt-get install postgresql)")
    base = tempfile.mkdtemp(prefix="vaplan-pg-")
    data = os.path.join(base, "data")
    prefix: list[str] = []
    if os.geteuid() == 0:  # postgres refuses to run as root
        shutil.chown(base, "postgres")
        os.chmod(base, 0o700)
        prefix = ["runuser", "-u", "postgres", "--"]
    subprocess.run([*prefix, f"{bindir}/initdb", "-D", data, "-U", "postgres", "--auth=trust", "-E", "UTF8"],
                   check=True, capture_output=True)
    port = _free_port()
    proc = subprocess.Popen(
        [*prefix, f"{bindir}/postgres", "-D", data, "-p", str(port), "-k", base,
         "-c", "listen_addresses=127.0.0.1", "-c", "fsync=off"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    url = f"postgresql://postgres@127.0.0.1:{port}/postgres"
    try:
        import psycopg

        for _ in range(100):
            try:
                psycopg.connect(url.replace("postgresql://", "postgresql://"), connect_timeout=1).close()
                break
            except psycopg.OperationalError:
                if proc.poll() is not None:
                    pytest.fail("PostgreSQL server exited on start")
                time.sleep(0.1)
        else:
            pytest.fail("PostgreSQL server did not accept connections")
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
        shutil.rmtree(base, ignore_errors=True)
