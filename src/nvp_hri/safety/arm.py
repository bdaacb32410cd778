"""The whole arm in the cross-check: the UR5's links along the motion the controller really makes.

* **Kinematics** — the UR5's closed-form inverse kinematics (``ur-analytic-ik``, the standard UR
  DH parameters, which the URDF's ``base_link``…``tool0`` chain matches up to a half turn about z at
  the base). Along a motion, every sample takes the solution nearest the previous sample's joints,
  as the controller's own linear-move IK does; a solution that jumps more than
  ``max_joint_step`` (a wrist flip, a singularity) or leaves the joint limits makes the motion
  unreachable.
* **Geometry** — the links' collision shapes from the project's URDF (the UR5 collision meshes of
  ``ur_description`` and the gripper's boxes) in a PyBullet DIRECT client, against every obstacle box,
  the table slab and the operator's keep-out boxes, with PyBullet's closest-point query.
* **Continuity** — between two samples no point of the arm moves more than
  ``δ = 1.2 · Σ_i |Δq_i| · r_i`` (``r_i``: the reach beyond joint ``i``). Each sample's query asks for
  everything within ``clearance + δ/2``; where a neighbouring pair of samples leaves less than
  ``δ + 2·clearance`` between them, the interval is bisected (new IK, new query) until it is proven
  clear or ``δ`` is under a millimetre. So nothing can slip between samples, however thin.

Base frame, metres, radians for joints.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import DependencyMissing

#: base_link (this project's base frame) <- the DH base frame of ur-analytic-ik: a half turn about z.
_T_BASE_DH = np.diag([-1.0, -1.0, 1.0, 1.0])
#: How far (m) a point of each link can be from the axis of each joint before it (shoulder pan,
#: shoulder lift, elbow, wrist 1, wrist 2, wrist 3), rounded up from the UR5's DH lengths (a2 0.425,
#: a3 0.392, d4 0.109, d5 0.095, d6 0.082), the link meshes' radii (≤ 0.075 m) and the gripper
#: (0.08 m tool0 → TCP, 0.025 m of fingertip, 0.06 m palm half-width). A point of a link moves at most
#: Σ_i |Δq_i| · reach_i between two joint configurations close together.
LINK_REACH = {
    "base_link": (0.0,) * 6,
    "shoulder_link": (0.12, 0, 0, 0, 0, 0),
    "upper_arm_link": (0.55, 0.55, 0, 0, 0, 0),
    "forearm_link": (1.0, 0.95, 0.50, 0, 0, 0),
    "wrist_1_link": (1.05, 1.0, 0.55, 0.12, 0, 0),
    "wrist_2_link": (1.1, 1.05, 0.62, 0.2, 0.12, 0),
    "wrist_3_link": (1.15, 1.10, 0.70, 0.28, 0.2, 0.1),
    "ee_link": (1.15, 1.10, 0.70, 0.28, 0.2, 0.1),
    "gripper_palm": (1.25, 1.2, 0.8, 0.4, 0.32, 0.2),
    "left_finger": (1.25, 1.2, 0.8, 0.4, 0.32, 0.2),
    "right_finger": (1.25, 1.2, 0.8, 0.4, 0.32, 0.2),
}
#: A safety factor on that bound: the controller's joint path between two samples a few mm apart
#: is not exactly the straight joint-space line the bound is computed on.
REACH_FACTOR = 1.2
#: Links that stand on the table: never tested against the table slab.
_ON_TABLE = ("base_link", "shoulder_link")
TABLE = -1
OPERATOR = -2  # obstacle index reported for the operator's keep-out boxes


def _ur5():
    try:
        from ur_analytic_ik import ur5
    except ImportError as exc:  # a core dependency; this only fires in a broken install
        raise DependencyMissing("the arm check needs ur-analytic-ik: pip install 'ur-analytic-ik==0.1.0.post3'; "
                                f"import failed: {exc}") from None
    return ur5


@dataclass(frozen=True)
class Obstacle:
    """An axis-aligned box (base frame, m) the arm must keep ``clearance`` from; ``index``: its Γ
    index, :data:`TABLE` or :data:`OPERATOR`."""

    index: int
    min: tuple[float, float, float]
    max: tuple[float, float, float]
    name: str = ""


@dataclass
class ArmHit:
    """A link that comes within the clearance of an obstacle: at sample ``s`` of the motion."""

    link: str
    obstacle: int
    s: float
    tcp: tuple[float, float, float]
    distance: float


@dataclass
class ArmSweep:
    """What the arm does along motions: the joints at every sample (what the simulated arm
    executes), the hits, and why a motion cannot be made (None if it can)."""

    joints: list[np.ndarray] = field(default_factory=list)
    hits: list[ArmHit] = field(default_factory=list)
    unreachable: str | None = None
    samples: int = 0
    queries: int = 0
    ik_s: float = 0.0  # seconds spent in the kinematics (IK along the motion)


class ArmModel:
    """UR5 + gripper: closed-form IK and the links' collision shapes. Close it, or use ``with``."""

    def __init__(self, gripper_max_opening: float = 0.085, max_joint_step: float = 0.35):
        import pybullet as p

        from ..sim.assets import build_ur5_urdf
        from ..sim.cell import REST_JOINTS, _BoundClient, _quiet_c_stdout

        self._ik = _ur5()
        self.client = p.connect(p.DIRECT)
        self.p = _BoundClient(p, self.client)
        with _quiet_c_stdout():
            self.robot = self.p.loadURDF(str(build_ur5_urdf(gripper_max_opening)), [0, 0, 0], useFixedBase=True)
        self.max_joint_step = float(max_joint_step)
        pb = self.p
        # The per-sample calls, bound once (the bound client makes a partial on every attribute).
        self._reset_many = functools.partial(p.resetJointStatesMultiDof, physicsClientId=self.client)
        self._get_aabb = functools.partial(p.getAABB, physicsClientId=self.client)
        self._closest = functools.partial(p.getClosestPoints, physicsClientId=self.client)
        self.arm_joints, self.finger_joints, self.link_names = [], [], {}
        lower, upper = [], []
        for j in range(pb.getNumJoints(self.robot)):
            info = pb.getJointInfo(self.robot, j)
            self.link_names[j] = info[12].decode()
            if info[2] == pb.JOINT_REVOLUTE:
                self.arm_joints.append(j)
                lower.append(info[8])
                upper.append(info[9])
            elif info[2] == pb.JOINT_PRISMATIC:
                self.finger_joints.append(j)
        self.link_index = {v: k for k, v in self.link_names.items()}
        self.joint_lower, self.joint_upper = np.array(lower), np.array(upper)
        self.collision_links = [j for j in self.link_names if pb.getCollisionShapeData(self.robot, j)]
        self._on_table = {self.link_index[n] for n in _ON_TABLE}
        # tool0 -> tcp, read off the URDF so the gripper's TCP offset has one source.
        self._set(np.zeros(6))
        self.T_tool0_tcp = np.linalg.inv(self._link_pose("tool0")) @ self._link_pose("tcp")
        self._T_tcp_tool0 = np.linalg.inv(self.T_tool0_tcp)
        self.rest_joints = np.array(REST_JOINTS)
        self._scene_key: tuple | None = None
        self._scene_bodies: list[tuple[Obstacle, int]] = []
        self._obstacle_lo = self._obstacle_hi = None
        self._reach = np.array([LINK_REACH.get(self.link_names[j], LINK_REACH["right_finger"])
                                for j in self.collision_links])  # (links, 6)

    def close(self) -> None:
        import pybullet as p

        if self.client is not None:
            p.disconnect(self.client)
            self.client = None

    def __enter__(self) -> ArmModel:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- kinematics -------------------------------------------------------------------------------
    def _set(self, q) -> None:
        self._reset_many(self.robot, self.arm_joints, [[float(v)] for v in q])

    def set_fingers(self, opening: float) -> None:
        for j in self.finger_joints:
            self.p.resetJointState(self.robot, j, opening / 2.0)

    def _link_pose(self, name: str) -> np.ndarray:
        from scipy.spatial.transform import Rotation

        st = self.p.getLinkState(self.robot, self.link_index[name], computeForwardKinematics=True)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = Rotation.from_quat(st[5]).as_matrix(), st[4]
        return T

    def fk(self, q) -> np.ndarray:
        """T_base_tcp (4x4) at joints ``q``."""
        return _T_BASE_DH @ self._ik.forward_kinematics(*[float(v) for v in q]) @ self.T_tool0_tcp

    def ik(self, position, rotation, seed) -> np.ndarray | None:
        """Joints putting the TCP at ``position`` with ``rotation`` (base <- tool), the solution
        nearest ``seed`` (each joint taken in the turn nearest the seed), or None if there is none
        inside the joint limits."""
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = rotation, position
        T_dh_tool0 = _T_BASE_DH @ T @ self._T_tcp_tool0  # _T_BASE_DH is its own inverse
        seed = np.asarray(seed, dtype=float)
        sols = self._ik.inverse_kinematics(np.ascontiguousarray(T_dh_tool0))
        if not sols:
            return None
        q = np.array(sols, dtype=float)  # (solutions, 6)
        q = q[np.all(np.isfinite(q), axis=1)]
        q = q + 2 * np.pi * np.round((seed - q) / (2 * np.pi))  # each joint in the turn nearest the seed
        q = np.where(q < self.joint_lower, q + 2 * np.pi, q)
        q = np.where(q > self.joint_upper, q - 2 * np.pi, q)
        q = q[np.all((q >= self.joint_lower - 1e-9) & (q <= self.joint_upper + 1e-9), axis=1)]
        if not len(q):
            return None
        return q[int(np.argmax(-np.max(np.abs(q - seed), axis=1)))]

    def path_ik(self, positions, rotations, seed) -> tuple[list[np.ndarray], str | None]:
        """Joints along samples of a motion, each the solution nearest the previous one (as the
        controller's own IK follows a linear move). Returns (joints so far, why it stops or None)."""
        n = len(positions)
        T = np.zeros((n, 4, 4))
        T[:, :3, :3], T[:, :3, 3], T[:, 3, 3] = rotations, positions, 1.0
        T = _T_BASE_DH @ T @ self._T_tcp_tool0
        lower, upper, two_pi = self.joint_lower, self.joint_upper, 2 * np.pi
        q = np.asarray(seed, dtype=float)
        out: list[np.ndarray] = []
        solve = self._ik.inverse_kinematics
        for k in range(n):
            sols = solve(np.ascontiguousarray(T[k]))
            if not sols:
                return out, f"no IK solution inside the joint limits at {np.round(positions[k], 3).tolist()}"
            c = np.array(sols)
            c = c + two_pi * np.round((q - c) / two_pi)
            c = np.where(c < lower, c + two_pi, np.where(c > upper, c - two_pi, c))
            ok = np.all((c >= lower - 1e-9) & (c <= upper + 1e-9) & np.isfinite(c), axis=1)
            if not ok.any():
                return out, f"no IK solution inside the joint limits at {np.round(positions[k], 3).tolist()}"
            jump = np.where(ok, np.max(np.abs(c - q), axis=1), np.inf)
            best = int(np.argmin(jump))
            if out and jump[best] > self.max_joint_step:
                return out, (f"the wrist would flip near {np.round(positions[k], 3).tolist()} "
                             f"({jump[best]:.2f} rad between samples: a singularity)")
            q = c[best]
            out.append(q)
        return out, None

    def home_joints(self, home_tcp, yaw_deg: float = 0.0, tilt_deg: float = 0.0) -> np.ndarray:
        """The elbow-up solution at ``home_tcp`` nearest the folded rest pose (the simulated arm's)."""
        from .motion import tool_rotation

        q = self.ik(np.asarray(home_tcp, float), tool_rotation(yaw_deg, tilt_deg), self.rest_joints)
        if q is None:
            raise ValueError(f"home TCP {list(home_tcp)} has no IK solution inside the joint limits")
        return q

    # -- obstacles --------------------------------------------------------------------------------
    def _load(self, obstacles: tuple[Obstacle, ...]) -> None:
        """One box body per obstacle (kept while the same obstacles come back)."""
        key = tuple((o.index, o.min, o.max) for o in obstacles)
        if key == self._scene_key:
            return
        pb = self.p
        for _, body in self._scene_bodies:
            pb.removeBody(body)
        self._scene_bodies = []
        for o in obstacles:
            lo, hi = np.asarray(o.min), np.asarray(o.max)
            half = np.maximum((hi - lo) / 2, 1e-4)
            shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half.tolist())
            self._scene_bodies.append((o, pb.createMultiBody(0, shape, -1, ((lo + hi) / 2).tolist())))
        if obstacles:
            self._obstacle_lo = np.array([o.min for o in obstacles], dtype=float)
            self._obstacle_hi = np.array([o.max for o in obstacles], dtype=float)
            # The base and shoulder stand on the table: never tested against it.
            self._allowed = np.array([[not (o.index == TABLE and link in self._on_table) for o in obstacles]
                                      for link in self.collision_links])
        else:
            self._obstacle_lo = self._obstacle_hi = None
        self._scene_key = key

    def _near(self, query: np.ndarray, exempt: frozenset[int]) -> dict[tuple[int, int], float]:
        """{(link, obstacle index): distance} of every link-obstacle pair nearer than ``query[link]``
        (m) at the current joints: link AABBs against the boxes first, PyBullet's exact
        closest points on the collision meshes only for the pairs that pass."""
        out: dict[tuple[int, int], float] = {}
        lo_all, hi_all = self._obstacle_lo, self._obstacle_hi
        if lo_all is None:
            return out
        aabb, robot = self._get_aabb, self.robot
        boxes = np.array([aabb(robot, link) for link in self.collision_links])  # (links, 2, 3)
        lo = boxes[:, 0, None, :] - query[:, None, None]
        hi = boxes[:, 1, None, :] + query[:, None, None]
        overlap = np.all((lo <= hi_all[None]) & (hi >= lo_all[None]), axis=2) & self._allowed  # (links, obstacles)
        for k, j in zip(*np.nonzero(overlap)):
            o, body = self._scene_bodies[j]
            if o.index in exempt:
                continue
            link = self.collision_links[k]
            for cp in self._closest(robot, body, float(query[k]), linkIndexA=link):
                key = (link, o.index)
                out[key] = min(out.get(key, np.inf), float(cp[8]))
        return out

    # -- the sweep ----------------------------------------------------------------------------------
    def sweep(self, motion, q_start, obstacles: tuple[Obstacle, ...], clearance: float,
              exempt: frozenset[int] = frozenset(), extra_reach: float = 0.0,
              step_m: float = 0.01, step_deg: float = 2.0) -> ArmSweep:
        """Follow ``motion`` (a :class:`~nvp_hri.safety.motion.Motion`) from joints ``q_start``:
        IK at every sample, then the links against ``obstacles`` (minus ``exempt``) with
        ``clearance`` (m), continuously (see the module docstring). ``extra_reach``: how far what
        the gripper holds reaches beyond the TCP (m), added to every joint's reach."""
        self._load(tuple(obstacles))
        import time

        out = ArmSweep()
        t_ik = time.perf_counter()
        s, positions, rotations = motion.samples(step_m, step_deg)
        qs, why = self.path_ik(positions, rotations, q_start)
        if why is not None:
            out.unreachable = why
            return out
        out.joints = qs
        out.samples = len(qs)
        out.ik_s = time.perf_counter() - t_ik
        reach = self._reach + float(extra_reach) * (self._reach > 0)  # (links, 6)

        def bound(qa, qb) -> np.ndarray:  # per link: how far any of its points moves from qa to qb
            return REACH_FACTOR * (reach @ np.abs(qb - qa)) + 1e-4

        deltas = np.array([bound(qs[k], qs[k + 1]) for k in range(len(qs) - 1)]) if len(qs) > 1 else np.zeros((1, len(reach)))
        query = clearance + 0.5 * deltas.max(axis=0) + 1e-4  # per link
        hits: dict[tuple[int, int], ArmHit] = {}

        def probe(sk: float, qk: np.ndarray) -> dict:
            self._set(qk)
            out.queries += 1
            near = self._near(query, exempt)
            for (link, index), dk in near.items():
                if dk < clearance and (link, index) not in hits:
                    tcp = tuple(float(v) for v in motion.positions([sk])[0])
                    hits[(link, index)] = ArmHit(self.link_names[link], index, sk, tcp, dk)
            return near

        def unproven(na: dict, nb: dict, delta: np.ndarray) -> bool:
            """A pair that might touch between two samples: the two distances leave no room."""
            for key in set(na) | set(nb):
                if key in hits:
                    continue  # already a collision: nothing more to learn here
                k = self.collision_links.index(key[0])
                da, db = na.get(key, query[k]), nb.get(key, query[k])
                if da + db <= delta[k] + 2 * clearance:
                    return True
            return False

        def refine(sa, qa, na, sb, qb, nb, depth=0) -> None:
            delta = bound(qa, qb)
            if depth > 10 or float(delta.max()) < 1e-3 or not unproven(na, nb, delta):
                return
            sm = 0.5 * (sa + sb)
            qm = self.ik(motion.positions([sm])[0], motion.rotations([sm])[0], qa)
            if qm is None:
                return
            nm = probe(sm, qm)
            refine(sa, qa, na, sm, qm, nm, depth + 1)
            refine(sm, qm, nm, sb, qb, nb, depth + 1)

        near = [probe(float(s[k]), qs[k]) for k in range(len(qs))]
        for k in range(len(qs) - 1):
            refine(float(s[k]), qs[k], near[k], float(s[k + 1]), qs[k + 1], near[k + 1])
        out.hits = sorted(hits.values(), key=lambda h: h.s)
        return out
