"""Finding ROS 1 from the venv, one node per process, and a roscore of our own.

Debian 12 packages ROS 1 (``apt-get install ros-core python3-rospy python3-tf2-ros
python3-message-filters python3-sensor-msgs python3-visualization-msgs python3-trajectory-msgs``)
into ``/usr/lib/python3/dist-packages``. A venv does not see that folder, so :func:`import_rospy`
appends it to ``sys.path`` *after* the venv's own packages (the venv's numpy stays the one in use)
when ``rospy`` is not importable already, e.g. from a ROS workspace's ``setup.bash``. The folder can
be named with ``NVP_HRI_ROS_PYTHONPATH`` (a ``:``-separated list). The user never edits
``PYTHONPATH``.

rospy allows one node per process: :func:`init_node` starts it once (without rospy's signal
handlers, so Ctrl-C stays the loop's) and every backend of the process shares it.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from ..errors import DependencyMissing, DeviceNotConnected

#: Where Debian installs ROS 1's Python packages.
DEBIAN_ROS_PYTHON = "/usr/lib/python3/dist-packages"
APT_LINE = ("apt-get install ros-core python3-rospy python3-rosbag python3-tf2-ros python3-message-filters "
            "python3-sensor-msgs python3-visualization-msgs python3-geometry-msgs python3-trajectory-msgs")

_lock = threading.Lock()
_node_name: str | None = None
_node_master: str | None = None  # the master this process's node registered with


def import_rospy():
    """The ``rospy`` module, found on ``sys.path`` or in Debian's ROS folder; DependencyMissing
    with the apt line when there is none."""
    try:
        import rospy
        return rospy
    except ImportError:
        pass
    extra = os.environ.get("NVP_HRI_ROS_PYTHONPATH", DEBIAN_ROS_PYTHON)
    for folder in extra.split(os.pathsep):
        if folder and Path(folder, "rospy").is_dir() and folder not in sys.path:
            sys.path.append(folder)  # after the venv's packages: they keep precedence
    try:
        import rospy
        return rospy
    except ImportError as exc:
        raise DependencyMissing(f"the ROS backends need ROS 1's Python packages: on Debian 12, {APT_LINE}; "
                                f"in a ROS workspace, source its setup.bash (import failed: {exc})") from None


def ros_available() -> str | None:
    """None when rospy and the message packages import; otherwise why not (for skips and doctor)."""
    try:
        import_rospy()
        import message_filters  # noqa: F401
        import sensor_msgs.msg  # noqa: F401
        import trajectory_msgs.msg  # noqa: F401
        import visualization_msgs.msg  # noqa: F401
    except (DependencyMissing, ImportError) as exc:
        return str(exc)
    return None


def master_uri() -> str:
    return os.environ.get("ROS_MASTER_URI", "http://localhost:11311")


def master_alive(timeout_s: float = 0.5, uri: str | None = None) -> bool:
    """Whether the ROS master at ``uri`` answers within ``timeout_s`` (default: the one this
    process's node registered with, else ``ROS_MASTER_URI``)."""
    import xmlrpc.client

    class _Transport(xmlrpc.client.Transport):
        def make_connection(self, host):
            conn = super().make_connection(host)
            conn.timeout = timeout_s
            return conn

    try:
        code, _, _ = xmlrpc.client.ServerProxy(uri or _node_master or master_uri(), transport=_Transport()).getPid("/nvp_hri_probe")
        return code == 1
    except (OSError, xmlrpc.client.Error):
        return False


def init_node(name: str, anonymous: bool = True, wait_s: float = 5.0):
    """Start this process's ROS node once (later calls return the same rospy); DeviceNotConnected
    when no master answers at ``ROS_MASTER_URI`` within ``wait_s`` seconds."""
    global _node_name, _node_master
    rospy = import_rospy()
    with _lock:
        if _node_name is not None:
            return rospy
        deadline = time.monotonic() + wait_s
        while not master_alive(uri=master_uri()):
            if time.monotonic() > deadline:
                raise DeviceNotConnected(f"no ROS master at {master_uri()} (start roscore, set ROS_MASTER_URI, "
                                         "or pass --start-roscore)")
            time.sleep(0.1)
        rospy.init_node(name, anonymous=anonymous, disable_signals=True, log_level=rospy.WARN)
        _node_name, _node_master = rospy.get_name(), master_uri()
    return rospy


def free_port() -> int:
    """A free TCP port of 127.0.0.1 below Linux's ephemeral range (32768-60999), so that no node's
    own XML-RPC server (which binds an ephemeral port) takes it between now and the master's start."""
    import random

    for _ in range(200):
        port = random.randrange(20000, 32000)
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return port
    raise DeviceNotConnected("no free port between 20000 and 32000 on 127.0.0.1 for a roscore")


def _descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (from /proc), deepest first."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry.name))
    out: list[int] = []

    def walk(p: int) -> None:
        for c in children.get(p, ()):
            walk(c)
            out.append(c)

    walk(pid)
    return out


class Roscore:
    """A roscore of our own on ``port`` (a free one by default), on 127.0.0.1; sets
    ``ROS_MASTER_URI`` for this process while it runs. ``with Roscore() as core:``."""

    def __init__(self, port: int | None = None, log_dir: str | None = None, export: bool = True):
        if shutil.which("roscore") is None:
            raise DependencyMissing(f"roscore is not installed: {APT_LINE}")
        self.port = port or free_port()
        self.uri = f"http://127.0.0.1:{self.port}"
        self.log_dir = log_dir
        self.export = export
        self.env = dict(os.environ, ROS_MASTER_URI=self.uri, ROS_IP="127.0.0.1")
        self.process: subprocess.Popen | None = None
        self._previous = None

    def start(self, wait_s: float = 20.0) -> Roscore:
        env = self.env
        env.pop("ROS_HOSTNAME", None)
        if self.log_dir:
            env["ROS_LOG_DIR"] = self.log_dir
        self.process = subprocess.Popen(["roscore", "-p", str(self.port)], env=env, stdin=subprocess.DEVNULL,
                                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        if self.export:
            self._previous = {k: os.environ.get(k) for k in ("ROS_MASTER_URI", "ROS_IP")}
            os.environ["ROS_MASTER_URI"], os.environ["ROS_IP"] = self.uri, "127.0.0.1"
        deadline = time.monotonic() + wait_s
        while not master_alive(uri=self.uri):
            if self.process.poll() is not None or time.monotonic() > deadline:
                self.stop()
                raise DeviceNotConnected(f"roscore on port {self.port} did not come up within {wait_s:.0f} s")
            time.sleep(0.1)
        return self

    def stop(self) -> None:
        """Stop the roscore (SIGINT to its process group, as Ctrl-C would) and restore the environment."""
        import signal

        if self.process is not None and self.process.poll() is None:
            try:
                os.killpg(self.process.pid, signal.SIGINT)
                self.process.wait(timeout=10)
            except (ProcessLookupError, subprocess.TimeoutExpired):
                self.kill()
        if self._previous is not None:
            for k, v in self._previous.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
            self._previous = None

    def kill(self) -> None:
        """Kill the master at once (SIGKILL to roscore and every process under it: roslaunch starts
        rosmaster in a session of its own), as a crashed or unplugged master host would go."""
        import signal

        if self.process is None:
            return
        for pid in [*_descendants(self.process.pid), self.process.pid]:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        self.process.wait()

    def __enter__(self) -> Roscore:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
