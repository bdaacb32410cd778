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
* **Continuity** — each link is held by a bounding sphere (radius ρ, centre fixed in the link);
  between two samples no point of the link moves more than ``δ = 1.2 · (|Δc| + ρ·θ)`` (``Δc``: the
  centre's shift, ``θ``: the link's turn). Each sample asks for everything within
  ``clearance + δ/2`` (spheres against the boxes first, PyBullet's exact closest points on the
  meshes for what is near); where two neighbouring samples leave less than ``δ + 2·clearance``
  between them, the interval is bisected (new IK, new query) until it is proven clear or ``δ`` is
  under a millimetre. So nothing can slip between samples, however thin.

Base frame, metres, radians for joints.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from ..errors import DependencyMissing

#: base_link (this project's base frame) <- the DH base frame of ur-analytic-ik: a half turn about z.
_T_BASE_DH = np.diag([-1.0, -1.0, 1.0, 1.0])
#: A safety factor on the bound of how far a link moves between two samples: between them the
#: controller's joint path is not exactly the rigid interpolation of the two link poses.
REACH_FACTOR = 1.2
#: Links that stand on the table: never tested against the table slab.
_ON_TABLE = ("base_link", "shoulder_link")
TABLE = -1
OPERATOR = -2  # obstacle index reported for the operator's keep-out boxes


def _rotate(quats: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Vectors ``v`` (n, 3) each rotated by its unit quaternion (n, 4; x, y, z, w):
    v + 2w (u × v) + 2 u × (u × v), with u the quaternion's vector part."""
    u, w = quats[:, :3], quats[:, 3:4]
    t = 2.0 * _cross(u, v)
    return v + w * t + _cross(u, t)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (n, 3) arrays (np.cross costs more for a handful of rows)."""
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=1)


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


@dataclass(frozen=True)
class AttachedBox:
    """A box rigid on the TCP (the gripper's box, a held object's): its centre (m) and orientation
    (3x3, box -> tool) in the tool frame, and half extents (m)."""

    centre: tuple[float, float, float]
    half: tuple[float, float, float]
    rotation: tuple = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))

    @property
    def reach(self) -> float:
        """How far (m) the box reaches from the TCP."""
        return float(np.linalg.norm(self.centre) + np.linalg.norm(self.half))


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
        self._link_states = functools.partial(p.getLinkStates, physicsClientId=self.client)
        self._link_slot = {link: k for k, link in enumerate(self.collision_links)}
        # The fingers stand open, as they are before every grasp (and wider than on any object).
        self.set_fingers(gripper_max_opening)
        self._sphere_offset, self._sphere_radius = self._bounding_spheres()
        # tool0 -> tcp, read off the URDF so the gripper's TCP offset has one source.
        self._set(np.zeros(6))
        self.T_tool0_tcp = np.linalg.inv(self._link_pose("tool0")) @ self._link_pose("tcp")
        self._T_tcp_tool0 = np.linalg.inv(self.T_tool0_tcp)
        self.rest_joints = np.array(REST_JOINTS)
        self._scene_key: tuple | None = None
        self._scene_bodies: list[tuple[Obstacle, int]] = []
        self._box_bodies: dict[tuple, int] = {}  # (min, max) -> body
        self._attached: dict[tuple, int] = {}  # half extents -> body of a box carried on the TCP
        self._obstacle_lo = self._obstacle_hi = None

    def _bounding_spheres(self) -> tuple[np.ndarray, np.ndarray]:
        """Per collision link, a sphere holding its collision shape: centre in the link frame
        (links, 3) and radius (links,), m. At zero joints each link's world AABB holds its mesh; the
        sphere around that box's corners, carried into the link frame, holds it at every pose."""
        self._set(np.zeros(6))
        states = self._link_states(self.robot, self.collision_links, computeForwardKinematics=True)
        offsets, radii = [], []
        for link, st in zip(self.collision_links, states):
            lo, hi = (np.asarray(v) for v in self._get_aabb(self.robot, link))
            centre = (lo + hi) / 2
            q = np.asarray([st[5]], dtype=float)
            inverse = q * np.array([-1.0, -1.0, -1.0, 1.0])  # the conjugate: world -> link frame
            offsets.append(_rotate(inverse, (centre - np.asarray(st[4]))[None])[0])
            radii.append(float(np.linalg.norm(hi - lo) / 2))
        return np.array(offsets), np.array(radii)

    def close(self) -> None:
        import pybullet as p

        if getattr(self, "client", None) is not None:
            p.disconnect(self.client)
            self.client = None

    def __del__(self):
        # The physics client is C memory (~58 MB): give it back when the last holder lets go.
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown: pybullet may be gone already
            pass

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

    def link_boxes(self, q, pad: float = 0.02) -> list[tuple[np.ndarray, np.ndarray]]:
        """Axis-aligned boxes (base frame, m) around every collision link of the arm and gripper at
        joints ``q`` (rad), padded by ``pad``: what perception leaves out of the camera's view."""
        self._set(q)
        boxes = []
        for link in self.collision_links:
            lo, hi = (np.asarray(v, dtype=float) for v in self._get_aabb(self.robot, link))
            boxes.append((lo - pad, hi + pad))
        return boxes

    def _link_pose(self, name: str) -> np.ndarray:
        from scipy.spatial.transform import Rotation

        st = self.p.getLinkState(self.robot, self.link_index[name], computeForwardKinematics=True)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = Rotation.from_quat(st[5]).as_matrix(), st[4]
        return T

    def fk(self, q) -> np.ndarray:
        """T_base_tcp (4x4) at joints ``q``."""
        return _T_BASE_DH @ self._ik.forward_kinematics(*[float(v) for v in q]) @ self.T_tool0_tcp

    def _targets(self, positions, rotations) -> np.ndarray:
        """T_dh_tool0 (n, 4, 4) for TCP poses (n, 3) / (n, 3, 3) in the base frame."""
        T = np.zeros((len(positions), 4, 4))
        T[:, :3, :3], T[:, :3, 3], T[:, 3, 3] = rotations, positions, 1.0
        return _T_BASE_DH @ T @ self._T_tcp_tool0  # _T_BASE_DH is its own inverse

    def _nearest(self, sols, seed: np.ndarray) -> tuple[np.ndarray, float] | None:
        """Of the closed form's solutions, the one nearest ``seed`` inside the joint limits (each joint
        in the turn nearest the seed) and its largest joint change; None if none is inside."""
        if not sols:
            return None
        two_pi = 2 * np.pi
        c = np.array(sols, dtype=float)
        c = c + two_pi * np.round((seed - c) / two_pi)
        c = np.where(c < self.joint_lower, c + two_pi, np.where(c > self.joint_upper, c - two_pi, c))
        ok = np.all((c >= self.joint_lower - 1e-9) & (c <= self.joint_upper + 1e-9) & np.isfinite(c), axis=1)
        if not ok.any():
            return None
        jump = np.where(ok, np.max(np.abs(c - seed), axis=1), np.inf)
        best = int(np.argmin(jump))
        return c[best], float(jump[best])

    def ik(self, position, rotation, seed) -> np.ndarray | None:
        """Joints putting the TCP at ``position`` with ``rotation`` (base <- tool), the solution
        nearest ``seed`` (each joint taken in the turn nearest the seed), or None if there is none
        inside the joint limits."""
        T = self._targets(np.asarray(position, float)[None], np.asarray(rotation, float)[None])[0]
        found = self._nearest(self._ik.inverse_kinematics(np.ascontiguousarray(T)), np.asarray(seed, dtype=float))
        return None if found is None else found[0]

    def path_ik(self, positions, rotations, seed) -> tuple[list[np.ndarray], str | None]:
        """Joints along samples of a motion, each the solution nearest the previous one (as the
        controller's own IK follows a linear move). Returns (joints so far, why it stops or None)."""
        T = self._targets(positions, rotations)
        q = np.asarray(seed, dtype=float)
        solve = self._ik.inverse_kinematics
        all_sols = [solve(np.ascontiguousarray(T_k)) for T_k in T]
        fast = self._follow_branch(all_sols, q)
        if fast is not None:
            return fast, None
        out: list[np.ndarray] = []
        for k, sols in enumerate(all_sols):
            found = self._nearest(sols, q)
            if found is None:
                return out, f"no IK solution inside the joint limits at {np.round(positions[k], 3).tolist()}"
            q, jump = found
            if out and jump > self.max_joint_step:
                return out, (f"the wrist would flip near {np.round(positions[k], 3).tolist()} "
                             f"({jump:.2f} rad between samples: a singularity)")
            out.append(q)
        return out, None

    def _follow_branch(self, all_sols, seed) -> list[np.ndarray] | None:
        """The same answer as the sample-by-sample rule, vectorised, when it is plain: every sample
        has the full set of 8 solutions (the closed form's order is the branch), the first sample's
        nearest one is followed, stays inside the limits, never jumps, and is the nearest at every
        sample. None when any of that fails (the caller then goes sample by sample)."""
        if len(all_sols) < 2 or any(len(x) != 8 for x in all_sols):
            return None
        S = np.array(all_sols)  # (samples, 8, 6)
        if not np.all(np.isfinite(S)):
            return None
        two_pi = 2 * np.pi
        first = S[0] + two_pi * np.round((seed - S[0]) / two_pi)
        first = np.where(first < self.joint_lower, first + two_pi, np.where(first > self.joint_upper, first - two_pi, first))
        inside = np.all((first >= self.joint_lower - 1e-9) & (first <= self.joint_upper + 1e-9), axis=1)
        if not inside.any():
            return None
        b = int(np.argmin(np.where(inside, np.max(np.abs(first - seed), axis=1), np.inf)))
        d = np.diff(S[:, b], axis=0)
        d = (d + np.pi) % two_pi - np.pi
        path = first[b] + np.vstack([np.zeros(6), np.cumsum(d, axis=0)])
        if np.any(path < self.joint_lower - 1e-9) or np.any(path > self.joint_upper + 1e-9):
            return None
        if np.max(np.abs(d)) > self.max_joint_step:
            return None
        prev = path[:-1, None, :]
        cand = S[1:] + two_pi * np.round((prev - S[1:]) / two_pi)
        cost = np.max(np.abs(cand - prev), axis=2)  # (samples - 1, 8)
        if np.any(cost[:, b] > cost.min(axis=1) + 1e-12):
            return None
        return list(path)

    def home_joints(self, home_tcp, yaw_deg: float = 0.0, tilt_deg: float = 0.0) -> np.ndarray:
        """The elbow-up solution at ``home_tcp`` nearest the folded rest pose (the simulated arm's)."""
        from .motion import tool_rotation

        q = self.ik(np.asarray(home_tcp, float), tool_rotation(yaw_deg, tilt_deg), self.rest_joints)
        if q is None:
            raise ValueError(f"home TCP {list(home_tcp)} has no IK solution inside the joint limits")
        return q

    # -- obstacles --------------------------------------------------------------------------------
    def _load(self, obstacles: tuple[Obstacle, ...]) -> None:
        """One box body per obstacle box, kept for when the same box comes back (a plan's release
        moves one object; the next check has it where it was)."""
        key = tuple((o.index, o.min, o.max) for o in obstacles)
        if key == self._scene_key:
            return
        pb = self.p
        if len(self._box_bodies) > 4096:  # bounded: a long session sees many scenes
            for body in self._box_bodies.values():
                pb.removeBody(body)
            self._box_bodies.clear()
        self._scene_bodies = [(o, self._box_body(o)) for o in obstacles]
        if obstacles:
            self._obstacle_lo = np.array([o.min for o in obstacles], dtype=float)
            self._obstacle_hi = np.array([o.max for o in obstacles], dtype=float)
            tables = [j for j, o in enumerate(obstacles) if o.index == TABLE]
            self._table_slot = tables[0] if tables else None
            # The base and shoulder stand on the table: never tested against it.
            self._allowed = np.array([[not (o.index == TABLE and link in self._on_table) for o in obstacles]
                                      for link in self.collision_links])
        else:
            self._obstacle_lo = self._obstacle_hi = None
            self._table_slot = None
        self._scene_key = key

    def _frames(self) -> tuple[np.ndarray, np.ndarray]:
        """At the current joints: every collision link's bounding-sphere centre (links, 3; base
        frame, m) and its frame's orientation as a unit quaternion (links, 4; x, y, z, w)."""
        states = self._link_states(self.robot, self.collision_links, computeForwardKinematics=True)
        pose = np.array([st[4] + st[5] for st in states])  # (links, 7): position, quaternion
        quat = pose[:, 3:]
        return pose[:, :3] + _rotate(quat, self._sphere_offset), quat

    def _table_gaps(self, centres: np.ndarray) -> np.ndarray:
        """Per link at the current joints: how far (m) its AABB's bottom is above the table top, for
        the links whose bounding sphere reaches within 0.1 m of it (a long link's sphere is much
        rounder than the link; inf for the others)."""
        gaps = np.full(len(self.collision_links), np.inf)
        if self._table_slot is None:
            return gaps
        top = self._obstacle_hi[self._table_slot, 2]
        for k in np.flatnonzero(centres[:, 2] - self._sphere_radius - top < 0.1):
            gaps[k] = self._get_aabb(self.robot, self.collision_links[k])[0][2] - top
        return gaps

    def _candidates_along(self, centres: np.ndarray, query: np.ndarray, exempt: frozenset[int],
                          table_gaps: np.ndarray | None = None) -> list[list]:
        """Per sample, the (link slot, obstacle slot) pairs whose bounding sphere comes within
        ``query`` (per link, m) of the obstacle's box (for the table, the link's AABB when it is
        given in ``table_gaps``, samples × links); ``centres``: (samples, links, 3)."""
        if self._obstacle_lo is None:
            return [[] for _ in range(len(centres))]
        c = centres[:, :, None, :]
        gap = np.maximum(0.0, np.maximum(self._obstacle_lo - c, c - self._obstacle_hi))  # (samples, links, obstacles, 3)
        dist = np.sqrt(np.einsum("nloi,nloi->nlo", gap, gap)) - self._sphere_radius[None, :, None]
        if table_gaps is not None and self._table_slot is not None:
            j = self._table_slot
            dist[:, :, j] = np.maximum(dist[:, :, j], np.where(np.isfinite(table_gaps), table_gaps, dist[:, :, j]))
        allowed = self._allowed & ~np.array([o.index in exempt for o, _ in self._scene_bodies])[None, :]
        mask = (dist <= query[None, :, None]) & allowed[None]
        out: list[list] = [[] for _ in range(len(centres))]
        for n, k, j in zip(*np.nonzero(mask)):
            out[n].append((k, j))
        return out

    def _narrow(self, candidates, query: np.ndarray) -> dict[tuple[int, int], float]:
        """{(link, obstacle index): distance} from PyBullet's closest points on the collision meshes."""
        out: dict[tuple[int, int], float] = {}
        closest, robot = self._closest, self.robot
        for k, j in candidates:
            o, body = self._scene_bodies[j]
            link = self.collision_links[k]
            for cp in closest(robot, body, float(query[k]), linkIndexA=link):
                key = (link, o.index)
                out[key] = min(out.get(key, np.inf), float(cp[8]))
        return out

    # -- boxes carried on the TCP ------------------------------------------------------------------
    def _attached_body(self, box: AttachedBox) -> int:
        key = tuple(round(v, 6) for v in box.half)
        body = self._attached.get(key)
        if body is None:
            pb = self.p
            shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=list(box.half))
            body = self._attached[key] = pb.createMultiBody(0, shape, -1, [0, 0, -10])
        return body

    def sweep_attached(self, motion, box: AttachedBox, obstacle: Obstacle, clearance: float,
                       step_m: float = 0.01, step_deg: float = 2.0) -> tuple[float, float] | None:
        """Does ``box``, carried on the TCP along ``motion``, come within ``clearance`` (m; negative:
        may press in that far) of ``obstacle``? Exact box-box distances (PyBullet) at samples, proven
        between them as the arm's links are (a point of the box moves at most
        1.2 · (|Δp| + reach · θ) between samples). Returns (s, distance) of the first contact, or None."""
        from scipy.spatial.transform import Rotation

        pb, body, other = self.p, self._attached_body(box), self._box_body(obstacle)
        R_box = np.asarray(box.rotation, dtype=float)
        c_box = np.asarray(box.centre, dtype=float)
        reset = functools.partial(pb.resetBasePositionAndOrientation, body)
        closest = self._closest
        s, positions, rotations = motion.samples(step_m, step_deg)
        turn = np.radians(motion.turn_deg) / max(len(s) - 1, 1)
        move = np.linalg.norm(positions[1] - positions[0]) if len(s) > 1 else 0.0
        delta = REACH_FACTOR * (move + box.reach * turn) + 1e-4
        query = max(clearance, 0.0) + 0.5 * delta + 1e-4

        def distance(sk: float, pos=None, R=None) -> float:
            if pos is None:
                pos, R = motion.positions([sk])[0], motion.rotations([sk])[0]
            quat = Rotation.from_matrix(R @ R_box).as_quat()
            reset((pos + R @ c_box).tolist(), quat.tolist())
            points = closest(body, other, query)
            return min((float(cp[8]) for cp in points), default=query)

        d = [distance(float(sk), positions[k], rotations[k]) for k, sk in enumerate(s)]
        for k, dk in enumerate(d):
            if dk < clearance:
                return float(s[k]), dk

        def first_contact(sa, da, sb, db, dl, depth=0):
            if da + db > dl + 2 * clearance:
                return None
            if dl < 1e-3 or depth > 12:  # cannot be proven clear at a millimetre: count it
                return sa, min(da, db)
            sm = 0.5 * (sa + sb)
            dm = distance(sm)
            if dm < clearance:
                return sm, dm
            return first_contact(sa, da, sm, dm, dl / 2, depth + 1) or first_contact(sm, dm, sb, db, dl / 2, depth + 1)

        for k in range(len(s) - 1):
            hit = first_contact(float(s[k]), d[k], float(s[k + 1]), d[k + 1], delta)
            if hit is not None:
                return hit
        return None

    def _box_body(self, o: Obstacle) -> int:
        """The box body of an obstacle's geometry, made once and kept."""
        geometry = (o.min, o.max)
        body = self._box_bodies.get(geometry)
        if body is None:
            pb = self.p
            lo, hi = np.asarray(o.min), np.asarray(o.max)
            shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=np.maximum((hi - lo) / 2, 1e-4).tolist())
            body = self._box_bodies[geometry] = pb.createMultiBody(0, shape, -1, ((lo + hi) / 2).tolist())
        return body

    # -- the sweep ----------------------------------------------------------------------------------
    def sweep(self, motion, q_start, obstacles: tuple[Obstacle, ...], clearance: float,
              exempt: frozenset[int] = frozenset(),
              step_m: float = 0.01, step_deg: float = 2.0) -> ArmSweep:
        """Follow ``motion`` (a :class:`~nvp_hri.safety.motion.Motion`) from joints ``q_start``:
        IK at every sample, then the links against ``obstacles`` (minus ``exempt``) with
        ``clearance`` (m), continuously (see the module docstring)."""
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
        hits: dict[tuple[int, int], ArmHit] = {}
        radius = self._sphere_radius  # (links,)

        def moved(fa, fb) -> np.ndarray:
            """Per link: how far any of its points moves between two samples' link frames — the
            centre's shift plus the radius times the turn, with REACH_FACTOR for the path between."""
            (ca, qa), (cb, qb) = fa, fb
            turn = 2.0 * np.arccos(np.clip(np.abs(np.sum(qa * qb, axis=1)), 0.0, 1.0))
            return REACH_FACTOR * (np.linalg.norm(cb - ca, axis=1) + radius * turn) + 1e-4

        frames, table_gaps = [], []
        for k in range(len(qs)):
            self._set(qs[k])
            frames.append(self._frames())
            table_gaps.append(self._table_gaps(frames[-1][0]))
        centres = np.stack([f[0] for f in frames])  # (samples, links, 3)
        quats = np.stack([f[1] for f in frames])  # (samples, links, 4)
        if len(qs) > 1:
            turn = 2.0 * np.arccos(np.clip(np.abs(np.sum(quats[1:] * quats[:-1], axis=2)), 0.0, 1.0))
            deltas = REACH_FACTOR * (np.linalg.norm(centres[1:] - centres[:-1], axis=2) + radius * turn) + 1e-4
        else:
            deltas = np.zeros((1, len(radius)))
        query = clearance + 0.5 * deltas.max(axis=0) + 1e-4  # per link
        candidates_at = self._candidates_along(centres, query, exempt, np.stack(table_gaps))

        def probe(sk: float, qk: np.ndarray, candidates, joints_set: bool) -> dict:
            if not candidates:
                return {}
            if not joints_set:
                self._set(qk)
            out.queries += 1
            near = self._narrow(candidates, query)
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
                k = self._link_slot[key[0]]
                da, db = na.get(key, query[k]), nb.get(key, query[k])
                if da + db <= delta[k] + 2 * clearance:
                    return True
            return False

        def refine(sa, qa, fa, na, sb, qb, fb, nb, depth=0) -> None:
            delta = moved(fa, fb)
            if depth > 10 or float(delta.max()) < 1e-3 or not unproven(na, nb, delta):
                return
            sm = 0.5 * (sa + sb)
            qm = self.ik(motion.positions([sm])[0], motion.rotations([sm])[0], qa)
            if qm is None:
                return
            self._set(qm)
            fm = self._frames()
            gaps = self._table_gaps(fm[0])[None]
            nm = probe(sm, qm, self._candidates_along(fm[0][None], query, exempt, gaps)[0], True)
            refine(sa, qa, fa, na, sm, qm, fm, nm, depth + 1)
            refine(sm, qm, fm, nm, sb, qb, fb, nb, depth + 1)

        near = [probe(float(s[k]), qs[k], candidates_at[k], False) for k in range(len(qs))]
        for k in range(len(qs) - 1):
            if near[k] or near[k + 1]:
                refine(float(s[k]), qs[k], frames[k], near[k], float(s[k + 1]), qs[k + 1], frames[k + 1], near[k + 1])
        out.hits = sorted(hits.values(), key=lambda h: h.s)
        return out
