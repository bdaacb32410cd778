"""The scene representation Γ that flows from perception to pointing, planning and the cross-check.

Paper: Γ^k = (i, h, w, d, γ) with w = max x − min x, h = max y − min y, d = max z − min z over the
cluster's points and γ their mean. Here ``size`` = [w, h, d] is measured along the **robot base**
axes, so ``size[0]`` (w) is the extent along base x, ``size[1]`` (h) along base y and ``size[2]`` (d)
along base z — i.e. d is the object's vertical height above the table.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputFileError

#: How far (m) the measured table plane may lie from the base frame's z = 0 (the base stands on the
#: table); a scene whose table is farther off is a perception or calibration fault, not a table.
MAX_TABLE_OFFSET = 0.10
#: The farthest a point of an input file may lie from its frame's origin (m) on any axis: nothing a
#: camera of the cell sees is this far, and any larger value is a unit or encoding error (1e300
#: would overflow the geometry's squares into inf and NaN).
MAX_COORD = 100.0
#: An object is graspable when its narrower horizontal extent is at most the opening minus this (m).
GRASP_MARGIN = 0.005


def fits_gripper(size, gripper_max_opening: float, margin: float = GRASP_MARGIN, uncertainty: float = 0.0) -> bool:
    """True when the narrower horizontal extent (base x or y, metres), plus its measurement
    ``uncertainty`` (metres), fits the opening with margin."""
    return bool(min(float(size[0]), float(size[1])) + uncertainty <= gripper_max_opening - margin)


@dataclass(frozen=True, eq=False)
class SceneObject:
    """One segmented object, base frame, metres.

    centroid: (3,) γ, mean of the cluster's points (the paper's definition).
    center: (3,) centre of the axis-aligned box [min, max] of the points (what boxes are built on).
    size: (3,) [w, h, d] extents along base x, y, z.
    graspable: False when the object is wider than the gripper opens (kept as an obstacle).
    mask: optional (H, W) bool pixel mask in the camera image; points: optional (N, 3) base frame.
    """

    index: int
    centroid: np.ndarray
    size: np.ndarray
    graspable: bool
    center: np.ndarray | None = None
    mask: np.ndarray | None = field(default=None, repr=False)
    points: np.ndarray | None = field(default=None, repr=False)
    width_uncertainty: float = 0.0

    @property
    def box_center(self) -> np.ndarray:
        return self.centroid if self.center is None else self.center

    @property
    def box_min(self) -> np.ndarray:
        return self.box_center - self.size / 2

    @property
    def box_max(self) -> np.ndarray:
        return self.box_center + self.size / 2

    @property
    def top(self) -> float:
        return float(self.box_max[2])

    def to_dict(self) -> dict:
        d = {"index": self.index, "centroid": _r(self.centroid), "size": _r(self.size),
             "graspable": bool(self.graspable)}
        if self.center is not None:
            d["center"] = _r(self.center)
        if self.width_uncertainty:
            d["width_uncertainty"] = round(float(self.width_uncertainty), 5)
        return d


def why_not_graspable(obj: SceneObject, gripper_max_opening: float) -> str:
    """Why ``obj`` (not graspable) stays an obstacle, for the status line: too wide, or within its
    measurement uncertainty of what the gripper takes."""
    width = min(float(obj.size[0]), float(obj.size[1]))
    if obj.width_uncertainty > 0 and fits_gripper(obj.size, gripper_max_opening):
        return (f"object {obj.index} measures {width * 100:.1f} cm across, within its {obj.width_uncertainty * 1000:.0f} "
                f"mm measurement uncertainty of the {(gripper_max_opening - GRASP_MARGIN) * 100:.1f} cm the gripper "
                f"takes, so it stays an obstacle (the camera may not see all of it: move it into plain view)")
    return (f"object {obj.index} is {width * 100:.1f} cm wide: wider than the gripper's "
            f"{gripper_max_opening * 100:.1f} cm, so it stays an obstacle")


def _r(v) -> list[float]:
    return [round(float(x), 5) for x in v]


@dataclass(frozen=True)
class Scene:
    """Every object in view, the gripper's opening, and the table height (z of the support plane)."""

    objects: tuple[SceneObject, ...]
    gripper_max_opening: float
    table_height: float = 0.0
    frame: str = "base"

    def get(self, index: int) -> SceneObject:
        for o in self.objects:
            if o.index == index:
                return o
        raise KeyError(f"no object with index {index} in the scene (indices: {[o.index for o in self.objects]})")

    def __contains__(self, index: int) -> bool:
        return any(o.index == index for o in self.objects)

    def to_dict(self) -> dict:
        return {"frame": self.frame, "gripper_max_opening": self.gripper_max_opening,
                "table_height": self.table_height, "objects": [o.to_dict() for o in self.objects]}

    @classmethod
    def from_dict(cls, data: Any, source: str = "scene") -> Scene:
        def bad(msg: str) -> InputFileError:
            return InputFileError(f"{source}: {msg}")

        if not isinstance(data, dict):
            raise bad("expected a JSON object with 'objects' and 'gripper_max_opening'")
        if data.get("frame", "base") != "base":
            raise bad(f"frame: only 'base' scenes are accepted, got {data.get('frame')!r}")
        opening = data.get("gripper_max_opening")
        if isinstance(opening, bool) or not isinstance(opening, (int, float)) or not 0 < opening < 1:
            raise bad("gripper_max_opening: expected metres in (0, 1)")
        objs_in = data.get("objects")
        if not isinstance(objs_in, list):
            raise bad("objects: expected a list")
        objects, seen = [], set()
        for i, o in enumerate(objs_in):
            where = f"objects[{i}]"
            if not isinstance(o, dict):
                raise bad(f"{where}: expected an object")
            idx = o.get("index")
            if isinstance(idx, bool) or not isinstance(idx, int) or idx < 0:
                raise bad(f"{where}.index: expected an integer >= 0")
            if idx in seen:
                raise bad(f"{where}.index: duplicate index {idx}")
            seen.add(idx)
            vecs = {}
            for key in ("centroid", "size", "center"):
                if key == "center" and key not in o:
                    continue
                vecs[key] = parse_vec3(o.get(key), f"{source}: {where}.{key}")
            if np.any(vecs["size"] < 0):
                raise bad(f"{where}.size: extents must be >= 0")
            unc = o.get("width_uncertainty", 0.0)
            if isinstance(unc, bool) or not isinstance(unc, (int, float)) or not 0 <= unc < 1:
                raise bad(f"{where}.width_uncertainty: expected metres in [0, 1)")
            graspable = o.get("graspable")
            if graspable is None:
                graspable = fits_gripper(vecs["size"], opening, uncertainty=unc)
            elif not isinstance(graspable, bool):
                raise bad(f"{where}.graspable: expected true/false")
            objects.append(SceneObject(idx, vecs["centroid"], vecs["size"], graspable, vecs.get("center"),
                                       width_uncertainty=float(unc)))
        table = data.get("table_height", 0.0)
        try:
            table_z = float(table) if not isinstance(table, bool) and isinstance(table, (int, float)) else math.nan
        except OverflowError:
            table_z = math.nan
        if not math.isfinite(table_z) or abs(table_z) > MAX_TABLE_OFFSET:
            raise bad(f"table_height: expected metres within ±{MAX_TABLE_OFFSET} of the robot base "
                      f"(the base stands on the table, z = 0), got {table!r}")
        return cls(tuple(objects), float(opening), table_z)

    @classmethod
    def load(cls, path: str | Path) -> Scene:
        return cls.from_dict(read_json(path), str(path))


def parse_vec3(value: Any, where: str, limit: float = MAX_COORD) -> np.ndarray:
    """[x, y, z] of finite numbers (metres) within ±``limit`` from JSON, or InputFileError naming ``where``."""
    if not isinstance(value, (list, tuple)) or any(isinstance(v, bool) or not isinstance(v, (int, float))
                                                   for v in value):
        raise InputFileError(f"{where}: expected [x, y, z] numbers")
    try:
        arr = np.asarray(value, dtype=float)
    except OverflowError:  # an integer beyond a float's range
        raise InputFileError(f"{where}: expected metres within ±{limit:g} of the frame's origin, "
                             "got a number beyond a float's range") from None
    except (TypeError, ValueError):
        raise InputFileError(f"{where}: expected 3 finite numbers (metres)") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise InputFileError(f"{where}: expected 3 finite numbers (metres)")
    if np.any(np.abs(arr) > limit):
        raise InputFileError(f"{where}: expected metres within ±{limit:g} of the frame's origin, got "
                             f"[{', '.join(f'{v:g}' for v in arr)}]")
    return arr


def read_json(path: str | Path) -> Any:
    """Read a JSON file, turning I/O and syntax errors into InputFileError with the file name."""
    from .files import read_text

    text = read_text(path, "JSON file")
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputFileError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    except (ValueError, RecursionError) as exc:  # a number too long to convert, nesting too deep
        raise InputFileError(f"{path}: not readable JSON ({type(exc).__name__}: {str(exc)[:120]})") from None
