"""The UR5's own kinematics without a cell: the arm's URDF alone in a PyBullet DIRECT client, so a
robot without a kinematic model (the dry-run) checks IK and joint limits like the simulated arm."""

from __future__ import annotations

from types import SimpleNamespace


class ArmModel:
    """Just the UR5 + gripper (no table, no objects): what :class:`~nvp_hri.robots.sim.SimRobot`
    needs for IK, joint limits and wrist flips. Close it (or use it as a context manager)."""

    def __init__(self, home_tcp=(0.22, 0.0, 0.48), gripper_max_opening: float = 0.085):
        import pybullet as p

        from ..sim.assets import build_ur5_urdf
        from ..sim.cell import SimCell, _BoundClient, _quiet_c_stdout

        self.client = p.connect(p.DIRECT)
        self.p = _BoundClient(p, self.client)
        with _quiet_c_stdout():
            self.robot = self.p.loadURDF(str(build_ur5_urdf(gripper_max_opening)), [0, 0, 0], useFixedBase=True)
        SimCell._index_robot(self)  # the same joint/link bookkeeping as the cell's arm
        self.config = SimpleNamespace(home_tcp=tuple(home_tcp), gripper_max_opening=gripper_max_opening)
        self.objects: list = []
        self.table = -1

    def object_by_body(self, body):
        return None

    def close(self) -> None:
        import pybullet as p

        if self.client is not None:
            p.disconnect(self.client)
            self.client = None

    def __enter__(self) -> ArmModel:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
