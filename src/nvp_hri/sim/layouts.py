"""Cells unlike the demo's, to measure perception on what it was not tuned for.

The demo's cell has one camera pose (about 1.2 m from the table centre, 38 deg down) and one object
set (plate, bowls, cups, four unknowns of 7-21 cm). A lab's cell differs in both. A *varied layout*
draws, from its seed alone:

* the camera: 0.8-1.6 m from a point on the table, 25-65 deg of elevation, +-40 deg of azimuth
  around the demo's viewing direction, looking at the table region it then fills;
* 5-8 objects whose largest horizontal extent is 4-20 cm (log-uniform) and at least 3 cm tall:
  pybullet_data meshes scaled to that size (mug, a random_urdfs shape, small cube and sphere) and boxes and cylinders of random proportions and colours, placed where the camera sees
  them.

:data:`TUNING_SEEDS` are the layouts any setting may be tuned on; :data:`HELD_OUT_SEEDS` are kept
apart from all tuning and reported separately (``nvp-hri bench --only perception``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import objects as obj
from .cell import CellConfig

#: Layouts settings may be tuned on.
TUNING_SEEDS = range(0, 30)
#: Layouts no setting was tuned on: report them apart.
HELD_OUT_SEEDS = range(5000, 5030)

#: Smallest and largest object (largest horizontal extent, metres).
SIZE_RANGE = (0.04, 0.20)
#: Camera distance to the point it looks at (metres), elevation above the table (degrees) and
#: azimuth relative to the demo camera's (degrees).
DISTANCE_RANGE = (0.8, 1.6)
ELEVATION_RANGE = (25.0, 65.0)
AZIMUTH_RANGE = (-40.0, 40.0)
#: How many objects a layout has.
COUNT_RANGE = (5, 8)

# Largest horizontal extent and height of each mesh at scale 1 and yaw 0 (metres, pybullet_data's
# AABBs): the scale that gives a drawn size is size / extent, raised so that it stands >= MIN_HEIGHT.
# Left out: random_urdfs' flat shapes and the jenga block tumble as they settle, and a tumbled mesh's
# AABB, the ground truth, is loose; the duck's and the teddy's AABBs reach 1-3 cm below the table.
_MESHES = (
    ("mug", "objects/mug.urdf", 0.128, 0.106, True),
    ("odd shape 004", "random_urdfs/004/004.urdf", 0.099, 0.129, True),
    ("small cube", "cube_small.urdf", 0.050, 0.050, True),
    ("small sphere", "sphere_small.urdf", 0.060, 0.060, True),
)
#: Every object stands at least this tall (metres): what stands clear of the depth noise at 1.6 m.
MIN_HEIGHT = 0.03
#: The demo camera's horizontal direction from the table centre (base frame, degrees).
_DEMO_AZIMUTH = float(np.degrees(np.arctan2(-0.62, 1.20 - 0.50)))


@dataclass(frozen=True)
class VariedLayout:
    """One drawn cell. config: what :class:`~nvp_hri.sim.cell.SimCell` builds; the rest describes
    the camera (metres, degrees) for reports."""

    seed: int
    config: CellConfig
    camera_distance: float
    elevation_deg: float
    azimuth_deg: float


def _colour(rng) -> tuple[float, float, float, float]:
    hue = rng.uniform(0, 1)
    r, g, b = (np.clip(abs((hue * 6 + k) % 6 - 3) - 1, 0, 1) for k in (0, 4, 2))
    sat, val = rng.uniform(0.45, 0.9), rng.uniform(0.45, 0.95)
    return tuple(float(val * (1 - sat + sat * c)) for c in (r, g, b)) + (1.0,)


def _object(rng, k: int) -> obj.ObjectSpec:
    # Log-uniform: as many objects of 4-9 cm as of 9-20 cm, most of them graspable.
    size = float(np.exp(rng.uniform(*np.log(SIZE_RANGE))))
    kind = rng.integers(0, 4)
    if kind == 0:  # a box of random proportions: size along its longer side
        other = size * rng.uniform(0.35, 1.0)
        height = float(rng.uniform(MIN_HEIGHT, 0.15))
        dims = (size, other, height) if rng.uniform() < 0.5 else (other, size, height)
        return obj.ObjectSpec(f"box {k}", obj.UNKNOWN, _colour(rng), shape="box", dims=dims)
    if kind == 1:  # a cylinder standing up
        return obj.ObjectSpec(f"cylinder {k}", obj.UNKNOWN, _colour(rng), shape="cylinder",
                              dims=(size / 2, float(rng.uniform(MIN_HEIGHT, 0.15))))
    name, urdf, extent, height, recolour = _MESHES[int(rng.integers(0, len(_MESHES)))]
    scale = max(size / extent, MIN_HEIGHT / height)
    return obj.ObjectSpec(f"{name} {k}", obj.UNKNOWN, _colour(rng) if recolour else None, urdf=urdf,
                          scale=scale, yaw_choices=(0.0, 45.0, 90.0, 135.0))


def varied_layout(seed: int, image_size: tuple[int, int] = (640, 480)) -> VariedLayout:
    """Draw the camera pose and object set of layout ``seed`` (same seed, same layout)."""
    rng = np.random.default_rng([seed, 17])
    distance = float(rng.uniform(*DISTANCE_RANGE))
    elevation = float(rng.uniform(*ELEVATION_RANGE))
    azimuth = float(rng.uniform(*AZIMUTH_RANGE))
    # Look at a point of the table the arm reaches; the objects go where the camera sees them: a
    # region that shrinks with the camera's distance (45 deg vertical field of view).
    target = np.array([rng.uniform(0.42, 0.58), 0.0, 0.0])
    half_view = distance * np.tan(np.radians(22.5))
    half_x = min(0.6 * half_view, 0.24)
    half_y = min(0.8 * half_view, 0.36)
    a, e = np.radians(_DEMO_AZIMUTH + azimuth), np.radians(elevation)
    eye = target + distance * np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    specs = tuple(_object(rng, k) for k in range(int(rng.integers(COUNT_RANGE[0], COUNT_RANGE[1] + 1))))
    config = CellConfig(
        image_width=image_size[0], image_height=image_size[1],
        camera_eye=tuple(float(v) for v in eye), camera_target=tuple(float(v) for v in target),
        region_x=(float(max(target[0] - half_x, 0.32)), float(min(target[0] + half_x, 0.78))),
        region_y=float(half_y), region_radius=0.8,
        min_gap=0.03, min_visible_px=40, object_specs=specs)
    return VariedLayout(seed, config, distance, elevation, azimuth)
