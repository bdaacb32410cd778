"""The simulated cell: a table, a UR5 with a parallel gripper, an RGB-D camera and the table-top
objects, in a headless PyBullet world (TinyRenderer, no GPU, no display).

Frames: the world frame *is* the robot base frame (see :mod:`nvp_hri.geometry`); the table top is
the plane z = 0 on which the UR5 base stands.
"""

from __future__ import annotations

import contextlib
import functools
import os
import sys
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError, PerceptionError
from ..geometry import CameraIntrinsics, invert_transform, look_at
from . import objects as obj
from .assets import build_ur5_urdf

#: A folded, elbow-up arm pose (rad) held while objects settle; the robot solves its home from here.
REST_JOINTS = (0.0, -1.9, 1.9, -1.57, -1.57, 0.0)


@contextlib.contextmanager
def _quiet_c_stdout():
    """Silence PyBullet's C-level warnings (missing inertials on frame links) during loading."""
    fd = 1  # the C library writes to the process's fd 1 whatever sys.stdout is (pytest swaps it)
    try:
        sys.stdout.flush()
    except (AttributeError, ValueError):
        pass
    saved = os.dup(fd)
    with open(os.devnull, "w") as devnull:
        os.dup2(devnull.fileno(), fd)
        try:
            yield
        finally:
            os.dup2(saved, fd)
            os.close(saved)


@dataclass(frozen=True)
class CellConfig:
    """Geometry of the simulated cell (metres, degrees, base frame)."""

    image_width: int = 640
    image_height: int = 480
    vertical_fov_deg: float = 45.0
    camera_eye: tuple[float, float, float] = (1.20, -0.62, 0.72)
    camera_target: tuple[float, float, float] = (0.50, 0.0, 0.0)
    depth_noise_m: float = 0.0015  # 1-sigma at 1 m, grows with depth^2 like a stereo camera
    near: float = 0.10
    far: float = 3.0
    gripper_max_opening: float = 0.085
    #: Placement region for objects: x range, |y| bound, and max horizontal distance from the base.
    region_x: tuple[float, float] = (0.32, 0.74)
    region_y: float = 0.42
    region_radius: float = 0.76
    min_gap: float = 0.035
    n_unknown: int = 4
    min_visible_px: int = 300  # staging: every object shows at least this many pixels to the camera
    visibility_retries: int = 4
    home_tcp: tuple[float, float, float] = (0.22, 0.0, 0.48)
    #: The objects to place instead of the paper's living-room set (plate, bowls, cups and
    #: ``n_unknown`` unknowns), in this order; one that does not fit on the table is left out.
    #: :func:`nvp_hri.sim.layouts.varied_layout` draws such sets.
    object_specs: tuple[obj.ObjectSpec, ...] | None = None

    def __post_init__(self) -> None:
        if not 0.02 <= self.gripper_max_opening <= 0.2:
            raise ConfigError("CellConfig.gripper_max_opening must be within 0.02..0.2 m")
        if self.region_x[0] >= self.region_x[1]:
            raise ConfigError("CellConfig.region_x must be (min, max) with min < max")
        if not 10 <= self.vertical_fov_deg <= 120:
            raise ConfigError("CellConfig.vertical_fov_deg must be within 10..120 degrees")
        if not 0 <= self.n_unknown <= len(obj.UNKNOWN_POOL):
            raise ConfigError(f"CellConfig.n_unknown must be within 0..{len(obj.UNKNOWN_POOL)}")

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return CameraIntrinsics.from_fov(self.image_width, self.image_height, self.vertical_fov_deg)

    @property
    def T_base_cam(self) -> np.ndarray:
        return look_at(self.camera_eye, self.camera_target)


@dataclass
class SimObject:
    """Ground truth of one spawned object. For scoring only: perception never reads it."""

    body: int
    spec: obj.ObjectSpec

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def kind(self) -> str:
        return self.spec.kind


class _BoundClient:
    """The ``pybullet`` module with every call bound to one physics client: several cells (tests,
    benchmarks) can live in one process without a call reaching the wrong world."""

    def __init__(self, module, client: int):
        self._module = module
        self._client = client

    def __getattr__(self, name):
        attr = getattr(self._module, name)
        return functools.partial(attr, physicsClientId=self._client) if callable(attr) else attr


class SimCell:
    """Owns one PyBullet client with the cell in it. Use as a context manager or call ``close()``."""

    def __init__(self, config: CellConfig | None = None, seed: int = 0):
        import pybullet as p
        import pybullet_data

        self.config = config or CellConfig()
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.client = p.connect(p.DIRECT)
        self.p = _BoundClient(p, self.client)
        p = self.p
        self._data = pybullet_data.getDataPath()
        p.setGravity(0, 0, -9.81)
        p.setTimeStep(1.0 / 240.0)
        self.objects: list[SimObject] = []
        with _quiet_c_stdout():
            self._build_table()
            self.robot = p.loadURDF(str(build_ur5_urdf(self.config.gripper_max_opening)), [0, 0, 0],
                                    useFixedBase=True)
        self._index_robot()
        # Fold the arm up before anything is placed: its zero pose lies across the table.
        for j, q in zip(self.arm_joints, REST_JOINTS):
            p.resetJointState(self.robot, j, q)
        self._place_objects()
        self.settle(0.6)

    # -- construction -------------------------------------------------------------------------
    def _build_table(self) -> None:
        p = self.p
        p.loadURDF(f"{self._data}/plane.urdf", [0, 0, -0.74])
        half = [0.72, 0.80, 0.02]
        centre = [0.35, 0.0, -0.02]
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=[0.62, 0.47, 0.33, 1])
        self.table = p.createMultiBody(0, col, vis, centre)
        p.changeDynamics(self.table, -1, lateralFriction=1.0)

    def _index_robot(self) -> None:
        p = self.p
        self.arm_joints: list[int] = []
        self.finger_joints: list[int] = []
        self.link_index: dict[str, int] = {}
        for j in range(p.getNumJoints(self.robot)):
            info = p.getJointInfo(self.robot, j)
            jtype, link = info[2], info[12].decode()
            self.link_index[link] = j
            if jtype == p.JOINT_REVOLUTE:
                self.arm_joints.append(j)
            elif jtype == p.JOINT_PRISMATIC:
                self.finger_joints.append(j)
        self.tcp_link = self.link_index["tcp"]
        lower, upper = [], []
        for j in self.arm_joints:
            info = p.getJointInfo(self.robot, j)
            lower.append(info[8])
            upper.append(info[9])
        self.joint_lower = np.array(lower)
        self.joint_upper = np.array(upper)

    def _place_objects(self) -> None:
        """Rejection-sample non-overlapping positions; the seed fixes the whole layout."""
        cfg, p, rng = self.config, self.p, self.rng
        if cfg.object_specs is not None:
            specs = list(cfg.object_specs)
        else:
            # Half the unknown objects fit the gripper, half are too wide (obstacles); small ones are
            # placed first so that a crowded table drops a wide one rather than a pickable one.
            n_small = (cfg.n_unknown + 1) // 2
            small = rng.choice(len(obj.SMALL_UNKNOWNS), size=min(n_small, len(obj.SMALL_UNKNOWNS)), replace=False)
            wide = rng.choice(len(obj.WIDE_UNKNOWNS), size=min(cfg.n_unknown - len(small), len(obj.WIDE_UNKNOWNS)),
                              replace=False)
            specs = [obj.PLATE_SPEC, *obj.BOWLS, *obj.CUPS, *(obj.SMALL_UNKNOWNS[i] for i in sorted(small)),
                     *(obj.WIDE_UNKNOWNS[i] for i in sorted(wide))]
        self._placed: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # body -> (centre xy, half extents xy)
        for spec in specs:
            yaw = float(rng.choice(spec.yaw_choices)) + float(rng.uniform(-10, 10))
            body = obj.spawn(p, spec, [0, 0, 0], yaw, self._data)
            if not self._find_place(body):
                p.removeBody(body)  # the table is full: leave this unknown object out
                if spec.kind != obj.UNKNOWN:
                    raise PerceptionError(f"seed {self.seed}: could not place the {spec.name}")
                continue
            self.objects.append(SimObject(body, spec))
        # Stage the scene as a person would: nothing fully hidden from the camera behind a taller object.
        for _ in range(cfg.visibility_retries):
            _, _, ids = self.render()
            hidden = [o for o in self.objects if np.count_nonzero(ids == o.body) < cfg.min_visible_px]
            if not hidden:
                break
            for o in hidden:
                del self._placed[o.body]
                if not self._find_place(o.body):
                    raise PerceptionError(f"seed {self.seed}: could not re-place the hidden {o.name}")

    def _find_place(self, body: int) -> bool:
        """Move ``body`` to a random free spot of the region (footprints min_gap apart); False if none."""
        cfg, p, rng = self.config, self.p, self.rng
        lo, hi = obj.body_aabb(p, body)
        half = (hi[:2] - lo[:2]) / 2
        for _ in range(4000):
            xy = np.array([rng.uniform(*cfg.region_x), rng.uniform(-cfg.region_y, cfg.region_y)])
            if np.linalg.norm(xy) + np.linalg.norm(half) > cfg.region_radius:
                continue
            # Footprints (axis-aligned boxes) must stay min_gap apart along x or along y.
            if all(np.any(np.abs(xy - q) >= half + h + cfg.min_gap) for q, h in self._placed.values()):
                break
        else:
            return False
        self._placed[body] = (xy, half)
        pos, orn = p.getBasePositionAndOrientation(body)
        centre = (lo + hi) / 2
        p.resetBasePositionAndOrientation(body, (np.asarray(pos) + [xy[0] - centre[0], xy[1] - centre[1], 0.0]).tolist(), orn)
        return True

    # -- simulation ---------------------------------------------------------------------------
    def settle(self, seconds: float) -> None:
        """Step the physics for ``seconds`` of simulated time (240 Hz)."""
        for _ in range(int(seconds * 240)):
            self.p.stepSimulation()

    def aabb(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        return obj.body_aabb(self.p, body)

    def object_by_body(self, body: int) -> SimObject | None:
        return next((o for o in self.objects if o.body == body), None)

    def state_key(self) -> tuple:
        """Every body's pose and the robot's joint positions, rounded to 0.1 mm / 1e-4: equal keys
        render the same image (up to depth noise)."""
        p = self.p
        key = []
        for i in range(p.getNumBodies()):
            body = p.getBodyUniqueId(i)
            pos, orn = p.getBasePositionAndOrientation(body)
            key.append((body, *(round(v, 4) for v in (*pos, *orn))))
        key.extend(round(s[0], 4) for s in p.getJointStates(self.robot, list(range(p.getNumJoints(self.robot)))))
        return tuple(key)

    # -- camera -------------------------------------------------------------------------------
    def render(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Render the camera: RGB (H, W, 3) uint8, depth (H, W) float32 metres along the optical axis
        (0 where nothing was hit), ground-truth body id per pixel (H, W) int32 (-1 background).

        Depth gets stereo-like noise (sigma = depth_noise_m * z^2) drawn from the cell's RNG.
        """
        cfg = self.config
        K = cfg.intrinsics
        return self._render_view(cfg.T_base_cam, K.width, K.height, cfg.vertical_fov_deg, cfg.near, cfg.far,
                                 noise=cfg.depth_noise_m > 0)

    def _render_view(self, T_base_cam, width: int, height: int, vertical_fov_deg: float, near: float, far: float,
                     noise: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rgb, depth, body ids) of an optical-frame camera at ``T_base_cam`` (see :meth:`render`)."""
        p = self.p
        # OpenGL camera looks along -z with +y up; the optical frame looks along +z with +y down.
        T_cam_gl = np.diag([1.0, -1.0, -1.0, 1.0])
        view = invert_transform(T_base_cam @ T_cam_gl)
        proj = p.computeProjectionMatrixFOV(vertical_fov_deg, width / height, near, far)
        _, _, rgba, zbuf, seg = p.getCameraImage(width, height, view.T.ravel().tolist(), proj,
                                                 renderer=p.ER_TINY_RENDERER)
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3].copy()
        zbuf = np.asarray(zbuf, dtype=np.float64).reshape(height, width)
        depth = far * near / (far - (far - near) * zbuf)
        depth[zbuf >= 1.0 - 1e-7] = 0.0
        if noise:
            depth = depth + self.rng.normal(0.0, 1.0, depth.shape) * self.config.depth_noise_m * depth**2
            depth[zbuf >= 1.0 - 1e-7] = 0.0
        seg = np.asarray(seg, dtype=np.int64).reshape(height, width)
        body_ids = np.where(seg >= 0, seg & ((1 << 24) - 1), -1).astype(np.int32)
        return rgb, depth.astype(np.float32), body_ids

    @contextlib.contextmanager
    def alone(self, body: int, without_arm: bool = False):
        """Within the block, every other object (and with ``without_arm`` the arm) is moved 5 m below
        the table, out of every view; all are put back as they were afterwards. For scoring only."""
        p = self.p
        others = [o.body for o in self.objects if o.body != body] + ([self.robot] if without_arm else [])
        poses = {b: p.getBasePositionAndOrientation(b) for b in others}
        try:
            for b, (pos, orn) in poses.items():
                p.resetBasePositionAndOrientation(b, (pos[0], pos[1], pos[2] - 5.0), orn)
            yield
        finally:
            for b, (pos, orn) in poses.items():
                p.resetBasePositionAndOrientation(b, pos, orn)

    def true_box(self, body: int, resolution: float = 0.0005, eye_z: float = 0.45) -> tuple[np.ndarray, np.ndarray]:
        """The body's exact axis-aligned box (min, max corners, base frame, metres), for scoring only.

        PyBullet's AABB of a rotated body bounds its *local* AABB, so it is loose (a cylinder turned
        30 deg about its axis gets a box 37 % too wide, a mug's grows with its yaw). This renders the
        body alone from straight above (a camera at ``eye_z``, below the folded arm, ``resolution``
        metres per pixel at the table) and takes its footprint from its deprojected pixels; its
        heights are the AABB's (exact for a body turned about z only). The other objects and the
        arm (whose folded links can hang between) are moved away for the render and put back.
        """
        from ..geometry import deproject, transform_points

        lo, hi = self.aabb(body)
        centre = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, 0.0])
        half = float(max(hi[0] - lo[0], hi[1] - lo[1])) / 2 + 0.01
        size = int(np.ceil(2 * half / resolution * eye_z / max(eye_z - hi[2], 0.05)))
        fov = float(np.degrees(2 * np.arctan(half / max(eye_z - hi[2], 0.05))))  # the top fits in view too
        T = look_at(centre + [0.0, 0.0, eye_z], centre, up=(1.0, 0.0, 0.0))
        with self.alone(body, without_arm=True):
            _, depth, ids = self._render_view(T, size, size, fov, 0.01, eye_z + 0.2, noise=False)
        mine = ids == body
        if not mine.any():
            return lo, hi
        v, u = np.nonzero(mine)
        K = CameraIntrinsics.from_fov(size, size, fov)
        cam = deproject(depth, K, np.column_stack([u, v]))
        pts = transform_points(T, cam)
        # A silhouette pixel's centre lies on average half a pixel inside the outline.
        pad = 0.5 * float(np.median(cam[:, 2])) / K.fx
        return (np.array([pts[:, 0].min() - pad, pts[:, 1].min() - pad, lo[2]]),
                np.array([pts[:, 0].max() + pad, pts[:, 1].max() + pad, hi[2]]))

    def close(self) -> None:
        if self.client is not None:
            self.p.disconnect()
            self.client = None

    def __enter__(self) -> SimCell:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
