"""Helpers and fixtures of the ROS tests: a real ``rosmaster`` on a free loopback port, the
environment of the ROS processes the tests start, and (shared with tests/rosfuse) the host-built MCU
and pty pairs. A module of its own name (not ``conftest``), so the test modules import it
unambiguously; ``conftest.py`` re-exports the fixtures."""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from support import require

ROOT = Path(__file__).resolve().parents[2]
SRC = ROOT / "src"
HERE = Path(__file__).resolve().parent
PY = sys.executable
VAPLAN = [PY, "-m", "vaplan"]

_spec = importlib.util.spec_from_file_location("_rosfuse_fixtures", ROOT / "tests" / "rosfuse" / "conftest.py")
_rosfuse = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_rosfuse)
Pty = _rosfuse.Pty
FakeDevice = _rosfuse.FakeDevice
write_config = _rosfuse.write_config
rosfuse_host = _rosfuse.rosfuse_host
pty_pair = _rosfuse.pty_pair


LED = """
<CONTROL>
  <DEVICE_NAME>led
  <NUM_PARAMETERS>3
  <DATA_TYPES>0,1,2
"""


def read_packet(fd: int, timeout: float = 20.0) -> bytes:
    """Bytes the bridge wrote to the device side of a pty, up to the first LF."""
    import select

    data = b""
    end = time.monotonic() + timeout
    while b"\n" not in data and time.monotonic() < end:
        if select.select([fd], [], [], 0.1)[0]:
            data += os.read(fd, 256)
    return data


def ros1_available() -> bool:
    if shutil.which("rosmaster") is None:
        return False
    try:
        from vaplan.ros._debian import enable

        enable()
        return importlib.util.find_spec("rospy") is not None and importlib.util.find_spec("actionlib") is not None
    except ImportError:
        return False


@pytest.fixture(scope="session")
def msgs_dir():
    """One generated message cache for the whole session (every process of the tests shares it)."""
    d = tempfile.mkdtemp(prefix="vaplan-ros1-msgs-")
    old = os.environ.get("VAPLAN_ROS1_MSGS_DIR")
    os.environ["VAPLAN_ROS1_MSGS_DIR"] = d
    yield d
    if old is None:
        os.environ.pop("VAPLAN_ROS1_MSGS_DIR", None)
    else:
        os.environ["VAPLAN_ROS1_MSGS_DIR"] = old
    shutil.rmtree(d, ignore_errors=True)


@pytest.fixture
def rosmaster(msgs_dir):
    """A fresh ``rosmaster --core`` on 127.0.0.1:<free port>, stopped afterwards."""
    require(ros1_available(), "ROS 1 (rosmaster, python3-rospy, python3-actionlib)")
    from vaplan.ros.master import RosMaster

    with RosMaster() as m:
        yield m


@pytest.fixture
def ros_env(rosmaster, msgs_dir):
    """Environment of a process using the test master and this tree's vaplan."""
    env = {**os.environ, **rosmaster.env, "VAPLAN_ROS1_MSGS_DIR": msgs_dir,
           "PYTHONPATH": os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)}
    env.pop("ROS_HOSTNAME", None)
    return env


TASK = ROOT / "examples" / "pick_and_place_vap.yaml"
SERVER = ROOT / "examples" / "ros_module_server.py"


@pytest.fixture
def module_server(ros_env):
    """examples/ros_module_server.py serving every module of TASK, in its own process."""
    proc = subprocess.Popen([PY, str(SERVER), str(TASK), "--speed", "0.002", "--seed", "3"], env=ros_env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    assert line.startswith("serving 8 module actions"), proc.stderr.read() if proc.poll() is not None else line
    yield proc
    _, err = stop(proc, timeout=30)
    assert proc.returncode == 0, err


def topic_publishers(master, topic: str) -> list[str]:
    """Nodes publishing ``topic`` as the master sees them."""
    import xmlrpc.client

    with xmlrpc.client.ServerProxy(master.uri) as proxy:
        code, _msg, state = proxy.getSystemState("/test")
    if code != 1:
        return []
    return next((nodes for t, nodes in state[0] if t == topic), [])


def stop(proc: subprocess.Popen, sig=None, timeout: float = 20.0) -> tuple[str, str]:
    """Send ``sig`` (default SIGINT), wait, return (stdout, stderr)."""
    import signal

    if proc.poll() is None:
        proc.send_signal(sig or signal.SIGINT)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    return out or "", err or ""
