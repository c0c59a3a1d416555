"""The ROS tests' fixtures (defined in ros_helpers.py)."""

from ros_helpers import module_server, msgs_dir, pty_pair, ros_env, rosfuse_host, rosmaster  # noqa: F401
