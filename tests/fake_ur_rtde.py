"""ur_rtde faked at its module boundary: ``rtde_control``, ``rtde_receive`` and ``rtde_io`` with the
classes, method names, signatures and return types ur_rtde documents, over one simulated arm.

The arm moves the TCP linearly to an async ``moveL`` target at the commanded speed (sped up by
``time_scale``); ``stopL`` freezes it. Faults are injected per ``moveL`` call index.
"""

from __future__ import annotations

import math
import sys
import threading
import time
import types


class FakeArm:
    def __init__(self, pose, time_scale: float = 20.0):
        self.lock = threading.Lock()
        self.calls: list[tuple] = []
        self.pose = list(map(float, pose))
        self.time_scale = time_scale
        self.protective = False
        self.emergency = False
        self.safety_mode = 1
        self.connected = True
        self.stalled = False
        self._stamp = 0.0
        self._move = None  # (start pose, target, t0, duration)
        self.moves = 0
        # fault injection, by moveL call index (0-based)
        self.fail_moveL_at: int | None = None
        self.protective_during: int | None = None
        self.disconnect_during: int | None = None
        self.stall_during: int | None = None
        self.ik_fails_for_z_above: float | None = None
        self.tcp_ok = True

    def log(self, *call):
        with self.lock:
            self.calls.append(call)

    def names(self) -> list[str]:
        return [c[0] for c in self.calls]

    # -- the arm's motion ------------------------------------------------------------------------
    def update(self) -> None:
        with self.lock:
            if self._move is None:
                return
            start, target, t0, dur = self._move
            s = 1.0 if dur <= 0 else min(1.0, (time.perf_counter() - t0) / dur)
            self.pose = [a + s * (b - a) for a, b in zip(start, target)]
            k = self.moves - 1
            if s > 0.3 and k == self.protective_during and not self.protective:
                self.protective, self.safety_mode = True, 3
                self._move = None
            elif s > 0.3 and k == self.disconnect_during:
                self.connected = False
                self._move = None
            elif s > 0.3 and k == self.stall_during:
                self.stalled = True
            elif s >= 1.0:
                self._move = None

    def moving(self) -> bool:
        self.update()
        return self._move is not None

    def start_move(self, target, speed) -> bool:
        with self.lock:
            k = self.moves
            self.moves += 1
            if not self.connected or self.protective or self.emergency:
                return False
            if k == self.fail_moveL_at:
                self.protective, self.safety_mode = True, 3
                return False
            dist = math.dist(self.pose[:3], target[:3])
            turn = max(abs(a - b) for a, b in zip(self.pose[3:], target[3:]))
            dur = max(dist / speed, turn / 1.0) / self.time_scale
            self._move = (list(self.pose), list(target), time.perf_counter(), dur)
            return True

    def halt(self) -> None:
        self.update()
        with self.lock:
            self._move = None

    def stamp(self) -> float:
        if not self.stalled:
            self._stamp += 0.002
        return self._stamp


def install(monkeypatch, arm: FakeArm) -> None:
    """Put the three fake modules in sys.modules for the duration of a test."""

    class RTDEControlInterface:
        def __init__(self, hostname, frequency=-1.0, flags=1, ur_cap_port=50002, rt_priority=0):
            arm.log("RTDEControlInterface", hostname)

        def moveL(self, pose, speed=0.25, acceleration=1.2, asynchronous=False):
            arm.log("moveL", list(pose), speed, acceleration, asynchronous)
            ok = arm.start_move(pose, speed)
            if ok and not asynchronous:
                while arm.moving():
                    time.sleep(0.001)
            return ok

        def moveJ(self, q, speed=1.05, acceleration=1.4, asynchronous=False):
            arm.log("moveJ", list(q), speed, acceleration, asynchronous)
            return False

        def stopL(self, a=10.0, asynchronous=False):
            arm.log("stopL", a, asynchronous)
            arm.halt()

        def stopJ(self, a=2.0, asynchronous=False):
            arm.log("stopJ", a, asynchronous)
            arm.halt()

        def setTcp(self, tcp_offset):
            arm.log("setTcp", list(tcp_offset))
            return arm.tcp_ok

        def setPayload(self, mass, cog=()):
            arm.log("setPayload", mass, list(cog))
            return True

        def getInverseKinematicsHasSolution(self, x, qnear=(), max_position_error=1e-10, max_orientation_error=1e-10):
            arm.log("getInverseKinematicsHasSolution", list(x))
            return arm.ik_fails_for_z_above is None or x[2] <= arm.ik_fails_for_z_above

        def isPoseWithinSafetyLimits(self, pose):
            arm.log("isPoseWithinSafetyLimits", list(pose))
            return True

        def getAsyncOperationProgress(self):
            return 0 if arm.moving() else -1

        def isConnected(self):
            return arm.connected

        def disconnect(self):
            arm.log("control.disconnect")

    class RTDEReceiveInterface:
        def __init__(self, hostname, frequency=-1.0, variables=(), verbose=False, use_upper_range_registers=False,
                     rt_priority=0):
            arm.log("RTDEReceiveInterface", hostname)

        def getActualTCPPose(self):
            arm.update()
            return list(arm.pose)

        def getTimestamp(self):
            return arm.stamp()

        def getSafetyMode(self):
            return arm.safety_mode

        def getSafetyStatusBits(self):
            return 1 << (arm.safety_mode - 1)

        def getRobotMode(self):
            return 7

        def isProtectiveStopped(self):
            arm.update()
            return arm.protective

        def isEmergencyStopped(self):
            return arm.emergency

        def isConnected(self):
            arm.update()
            return arm.connected

        def disconnect(self):
            arm.log("receive.disconnect")

    class RTDEIOInterface:
        def __init__(self, hostname, verbose=False, use_upper_range_registers=False):
            arm.log("RTDEIOInterface", hostname)

        def setToolDigitalOut(self, output_id, signal_level):
            arm.log("setToolDigitalOut", output_id, signal_level)
            return arm.connected and not arm.protective

        def disconnect(self):
            arm.log("io.disconnect")

    for name, cls in (("rtde_control", RTDEControlInterface), ("rtde_receive", RTDEReceiveInterface),
                      ("rtde_io", RTDEIOInterface)):
        mod = types.ModuleType(name)
        setattr(mod, cls.__name__, cls)
        monkeypatch.setitem(sys.modules, name, mod)
