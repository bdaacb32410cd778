"""A real roscore for the ROS tests, and the simulated cell's nodes as processes.

The tests need ROS 1's Debian packages (``ros-core``, ``python3-rospy``, … — ``.ci/run`` installs
them); without them they skip with the apt line. Every roscore is started by the test on a free
port of 127.0.0.1 and stopped after it; no test talks to any other master.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from nvp_hri.ros.runtime import Roscore, ros_available

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "cell-ros.toml"


def require_ros():
    why = ros_available()
    if why is not None:
        pytest.skip(why)


def cell_file(tmp_path: Path, scenario: str = "S3", seed: int = 2, max_commands: int = 1, extra: str = "") -> Path:
    """examples/cell-ros.toml for one scenario and seed, ending after ``max_commands`` commands."""
    text = EXAMPLE.read_text()
    text = text.replace('scenario = "S3"', f'scenario = "{scenario}"').replace("seed = 2\n", f"seed = {seed}\n")
    text = text.replace("[live]\n", f"[live]\nmax_commands = {max_commands}\n") + extra
    path = tmp_path / f"cell-ros-{scenario}-{seed}.toml"
    path.write_text(text)
    return path


def nvp_hri(*args, env=None, **kwargs) -> subprocess.Popen:
    """``nvp-hri ARGS`` in its own process group (so a test can stop it as Ctrl-C would)."""
    return subprocess.Popen([sys.executable, "-m", "nvp_hri.cli", *map(str, args)], stdin=subprocess.DEVNULL,
                            start_new_session=True, env=env or dict(os.environ), **kwargs)


def interrupt(proc: subprocess.Popen, timeout: float = 20.0) -> int:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            return proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            return proc.wait()
    return proc.returncode


def wait_for(predicate, timeout: float, every: float = 0.05) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(every)
    return predicate()


# -- one master and one simulated cell for the whole session, in this process ------------------------
# rospy allows one node per process, bound to one master: tests that talk ROS from the test process
# share this master; a test that kills its master starts its own and runs every node as a process.
_shared: dict = {}


def shared_master() -> Roscore:
    require_ros()
    if "core" not in _shared:
        import atexit

        core = Roscore().start()
        _shared["core"] = core
        atexit.register(_close_shared)
    return _shared["core"]


def shared_sim_node(scenario: str = "S1", seed: int = 0):
    """The simulated cell's nodes in this process (a thread), on the shared master: joint states,
    the trajectory controller, camera topics and the operator's skeleton."""
    shared_master()
    if "node" not in _shared:
        from nvp_hri.sim.ros_node import SimNode
        from nvp_hri.sim.scenarios import load_scenarios
        from nvp_hri.sim.world import SimWorld, WorldConfig

        world = SimWorld(load_scenarios()[scenario], seed, WorldConfig(realtime=1.0))
        _shared["world"] = world
        _shared["node"] = SimNode(world).start()
    return _shared["node"]


def release_sim_node() -> None:
    """Stop the shared simulated cell's thread (a module's tests are done with it): its camera
    publishes 640×480 frames, which no other test should pay for."""
    node = _shared.pop("node", None)
    if node is not None:
        node.close()
        _shared.pop("world").close()


def _close_shared() -> None:
    release_sim_node()
    core = _shared.pop("core", None)
    if core is not None:
        core.stop()
