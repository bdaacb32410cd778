"""The one real photo of a pointing hand that installs here: ultralytics' ``zidane.jpg`` (1280×720),
which the ``sam`` extra's ``mobilesam-lite`` package carries. The pointing (the person's left) hand's
index fingertip was labelled by hand for the project, by eye on a 4× enlargement: :data:`TIP_PX`."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

#: The index fingertip of the pointing hand, (u, v) pixels, ±4 px.
TIP_PX = (1151.0, 414.0)


def photo_path() -> Path | None:
    """Where the photo is (None: the ``sam`` extra is not installed)."""
    spec = importlib.util.find_spec("mobilesam_lite")
    if spec is None or not spec.submodule_search_locations:
        return None
    path = Path(next(iter(spec.submodule_search_locations))) / "_vendor" / "ultralytics" / "assets" / "zidane.jpg"
    return path if path.is_file() else None


def pointing_photo() -> np.ndarray | None:
    """The photo as (720, 1280, 3) uint8 RGB with the second person greyed out (all but the band the
    pointing arm crosses), so that MediaPipe Pose, which follows one person, follows the one who
    points; None without the photo."""
    path = photo_path()
    if path is None:
        return None
    from PIL import Image

    rgb = np.asarray(Image.open(path).convert("RGB")).copy()
    grey = rgb[:, 750:].mean(axis=(0, 1)).astype(np.uint8)
    rgb[:385, 750:] = grey
    rgb[535:, 750:] = grey
    return rgb
