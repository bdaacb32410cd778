"""What the gripper holds, kept in Γ between commands — one implementation for the demo session and
the live loop.

The camera cannot see a held object well (the fingers cover it, it hangs off the arm the segmenter
filters out), so the loop keeps it itself: at the grasp it takes the object's Γ box and the TCP pose
the robot grasped it from (the shared motion model's pose at the grasp step), and after every
command it carries the box rigidly with the TCP pose the robot reports, orientation included.
Perception then leaves that box out of its masks and Γ gets the held object back under a new index.

Base frame, metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..actions import Plan, RobotState
from ..safety.motion import GripperAction, ToolPose, trajectory
from ..scene import Scene, SceneObject

#: How much (m) the held object's box is grown when perception leaves it out of its masks.
CARRIED_PAD = 0.02


def _pose_matrix(pose: ToolPose) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = pose.rotation, pose.xyz
    return T


def _corners(lo, hi) -> np.ndarray:
    return np.array([[x, y, z, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


@dataclass(frozen=True)
class Carried:
    """The held object: its Γ entry where it is now, and its box corners in the tool frame."""

    obj: SceneObject
    corners_tool: np.ndarray  # (8, 4) homogeneous, tool frame

    @classmethod
    def grasped(cls, obj: SceneObject, tcp_pose: ToolPose) -> Carried:
        """``obj`` taken by the gripper at TCP pose ``tcp_pose``."""
        T_tool_base = np.linalg.inv(_pose_matrix(tcp_pose))
        return cls(obj, _corners(obj.box_min, obj.box_max) @ T_tool_base.T)

    def at(self, tcp_pose: ToolPose) -> Carried:
        """The same object with the TCP now at ``tcp_pose``: its Γ box is the axis-aligned box of
        the rigidly carried corners (a turned object's box grows accordingly)."""
        world = (self.corners_tool @ _pose_matrix(tcp_pose).T)[:, :3]
        lo, hi = world.min(axis=0), world.max(axis=0)
        centre, size = (lo + hi) / 2, hi - lo
        shift = centre - self.obj.box_center
        obj = SceneObject(self.obj.index, self.obj.centroid + shift, size, True, centre)
        return Carried(obj, self.corners_tool)

    def exclude_box(self, pad: float = CARRIED_PAD) -> tuple[np.ndarray, np.ndarray]:
        """The box perception leaves out of its masks (padded by ``pad``)."""
        return self.obj.box_min - pad, self.obj.box_max + pad

    def into(self, scene: Scene) -> tuple[Scene, int]:
        """``scene`` with the held object added under the next free index, and that index."""
        idx = max((o.index for o in scene.objects), default=-1) + 1
        o = self.obj
        held = SceneObject(idx, o.centroid, o.size, True, o.box_center)
        return Scene(scene.objects + (held,), scene.gripper_max_opening, scene.table_height), idx


def after_plan(carried: Carried | None, plan: Plan, scene: Scene, start: RobotState, home_tcp,
               holds_now: bool, tcp_now: ToolPose) -> Carried | None:
    """What the gripper holds after ``plan`` ran from ``start``: the object of the plan's last grasp
    (its Γ box in ``scene``, taken at the grasp's TCP pose) or the one held before, carried to the
    robot's pose now — None when the robot says it holds nothing."""
    if not holds_now:
        return None
    pose = ToolPose(tuple(start.tcp), start.yaw_deg, start.tilt_deg, start.quat)
    for item in trajectory(plan, pose, home_tcp, start.held):
        if isinstance(item, GripperAction) and item.kind == "grasp" and item.target in scene:
            carried = Carried.grasped(scene.get(item.target), item.pose)
    return None if carried is None else carried.at(tcp_now)
