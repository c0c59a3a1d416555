"""A throwaway ROS 1 master on loopback (tests, benchmarks, a laptop without ``roscore``)."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import tempfile
import time
import xmlrpc.client

__all__ = ["RosMaster", "free_port", "rosmaster_available"]


def free_port() -> int:
    """A TCP port free on 127.0.0.1 right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rosmaster_available() -> bool:
    """Whether the ``rosmaster`` program is on ``PATH``."""
    return shutil.which("rosmaster") is not None


class RosMaster:
    """``rosmaster --core`` on ``127.0.0.1:port`` (a free port by default), in its own ``ROS_HOME``.

    ``env`` is what a ROS process needs to use it (``ROS_MASTER_URI``, ``ROS_IP``, ``ROS_HOME``).
    :meth:`restart` stops it and starts a new master on the same port (a new PID).

    Examples
    --------
    >>> with RosMaster() as m:                                   # doctest: +SKIP
    ...     env = {**os.environ, **m.env}
    """

    def __init__(self, port: int | None = None, *, home: str | None = None):
        self.port = port or free_port()
        self.uri = f"http://127.0.0.1:{self.port}"
        self._own_home = home is None
        self.home = home or tempfile.mkdtemp(prefix="vaplan-roshome-")
        self.proc: subprocess.Popen | None = None
        self.env = {"ROS_MASTER_URI": self.uri, "ROS_IP": "127.0.0.1", "ROS_HOME": self.home,
                    "ROS_LOG_DIR": os.path.join(self.home, "log")}

    def pid(self) -> int | None:
        """The running master's PID as it reports it, or ``None`` when it does not answer."""
        try:
            with xmlrpc.client.ServerProxy(self.uri) as proxy:
                code, _msg, pid = proxy.getPid("/vaplan_test")
            return int(pid) if code == 1 else None
        except (OSError, xmlrpc.client.Error):
            return None

    def start(self, timeout: float = 20.0) -> RosMaster:
        env = {**os.environ, **self.env}
        self.proc = subprocess.Popen(["rosmaster", "--core", "-p", str(self.port), "-w", "3"], env=env,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                     start_new_session=True)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                raise RuntimeError(f"rosmaster exited with {self.proc.returncode}")
            if self.pid() == self.proc.pid:
                return self
            time.sleep(0.05)
        self.stop()
        raise RuntimeError(f"rosmaster did not answer on {self.uri} within {timeout} s")

    def stop(self) -> None:
        p, self.proc = self.proc, None
        if p is not None and p.poll() is None:
            p.terminate()
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)

    def restart(self) -> None:
        self.stop()
        self.start()

    def __enter__(self) -> RosMaster:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
        if self._own_home:
            shutil.rmtree(self.home, ignore_errors=True)
