"""Reach the Debian ROS 1 Python packages from any CPython 3.11 (the project's virtualenv included).

Debian 12 ships ROS 1 (``python3-rospy``, ``python3-genpy``, ``python3-actionlib``, ...) for its own
``/usr/bin/python3`` under ``/usr/lib/python3/dist-packages``. A virtualenv does not see that
directory, and adding all of it to ``sys.path`` would let Debian's copies of unrelated packages
(numpy, yaml, ...) leak into the environment. :func:`enable` instead appends one import finder to
the *end* of ``sys.meta_path`` that answers only for the ROS modules (and the few pure-Python helpers
they import) and only when the environment itself does not have them: the virtualenv always wins.

The packages are pure Python except ``roslz4`` (bag compression), built for the CPython 3.11 ABI,
which every 3.11 interpreter shares. ``VAPLAN_ROS1_PYTHONPATH`` (``os.pathsep``-separated) replaces
the Debian directory, e.g. for a ROS install under ``/opt/ros/noetic``.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import os
import sys

from vaplan.errors import VaplanError

__all__ = ["ROS_MODULES", "APT_PACKAGES", "Ros1Missing", "enable", "require_ros1", "ros_path"]

DEBIAN_DIST = "/usr/lib/python3/dist-packages"

#: The Debian 12 packages vaplan's ROS 1 code needs.
APT_PACKAGES = ("python3-rospy", "python3-rosmaster", "python3-rostopic", "python3-genpy", "python3-actionlib",
                "python3-actionlib-msgs", "python3-std-msgs", "python3-rosbag")

#: Top-level modules the finder serves: ROS 1 itself, its message packages and the pure-Python
#: helpers it imports that a virtualenv usually lacks.
ROS_MODULES = frozenset({
    "rospy", "rosgraph", "rosmaster", "roslib", "rospkg", "catkin", "catkin_pkg", "genpy", "genmsg",
    "std_msgs", "sensor_msgs", "geometry_msgs", "actionlib", "actionlib_msgs", "rosgraph_msgs",
    "roscpp", "rosbag", "roslz4", "rostopic", "gnupg", "Cryptodome", "defusedxml", "distro",
    "netifaces", "dateutil", "docutils", "pyparsing", "em", "yaml", "_yaml",
})


def ros_path() -> list[str]:
    """Directories searched for the ROS 1 modules."""
    env = os.environ.get("VAPLAN_ROS1_PYTHONPATH")
    if env:
        return [p for p in env.split(os.pathsep) if p]
    return [DEBIAN_DIST]


class _RosFinder(importlib.abc.MetaPathFinder):
    def __init__(self, path: list[str]):
        self.path = path

    def find_spec(self, fullname, path=None, target=None):
        if "." in fullname or fullname not in ROS_MODULES:
            return None  # submodules are found through their package's __path__
        return importlib.machinery.PathFinder.find_spec(fullname, self.path)


class Ros1Missing(VaplanError, ImportError):
    """ROS 1's Python packages are not installed (the message says how to install them)."""


def require_ros1() -> None:
    """:func:`enable`, then raise :class:`Ros1Missing` unless rospy, genpy and actionlib import."""
    enable()
    missing = [m for m in ("rospy", "genpy", "actionlib", "std_msgs", "actionlib_msgs")
               if importlib.util.find_spec(m) is None]
    if missing:
        raise Ros1Missing(f"ROS 1 is not installed ({', '.join(missing)} missing): "
                          f"apt-get install {' '.join(APT_PACKAGES)}")


def enable() -> None:
    """Make the ROS 1 modules importable (idempotent); the environment's own packages win."""
    for f in sys.meta_path:
        if isinstance(f, _RosFinder):
            return
    sys.meta_path.append(_RosFinder(ros_path()))
