"""A throwaway PostgreSQL server on loopback for the tests and the data benchmarks.

``postgres_server()`` runs initdb in a temporary directory and starts ``postgres`` on a free port
listening on 127.0.0.1 only (as the ``postgres`` user when run as root), yields its URL and stops
it. It yields None when the PostgreSQL binaries are not installed (Debian: ``postgresql``).
"""

from __future__ import annotations

import contextlib
import glob
import os
import shutil
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator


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


class ServerError(RuntimeError):
    pass


@contextlib.contextmanager
def postgres_server() -> Iterator[str | None]:
    bindir = _pg_bin()
    if bindir is None:
        yield None
        return
    base = tempfile.mkdtemp(prefix="vaplan-pg-")
    data = os.path.join(base, "data")
    prefix: list[str] = []
    if os.geteuid() == 0:  # postgres refuses to run as root
        shutil.chown(base, "postgres")
        os.chmod(base, 0o700)
        prefix = ["runuser", "-u", "postgres", "--"]
    proc = None
    try:
        subprocess.run([*prefix, f"{bindir}/initdb", "-D", data, "-U", "postgres", "--auth=trust", "-E", "UTF8"],
                       check=True, capture_output=True)
        port = _free_port()
        proc = subprocess.Popen(
            [*prefix, f"{bindir}/postgres", "-D", data, "-p", str(port), "-k", base,
             "-c", "listen_addresses=127.0.0.1", "-c", "fsync=off"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )
        url = f"postgresql://postgres@127.0.0.1:{port}/postgres"
        import psycopg

        for _ in range(100):
            try:
                psycopg.connect(url, connect_timeout=1).close()
                break
            except psycopg.OperationalError:
                if proc.poll() is not None:
                    raise ServerError("PostgreSQL server exited on start") from None
                time.sleep(0.1)
        else:
            raise ServerError("PostgreSQL server did not accept connections")
        yield url
    finally:
        if proc is not None:
            proc.terminate()
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
        shutil.rmtree(base, ignore_errors=True)
