"""Class-agnostic segmentation backends behind one interface; build one by name with build_segmenter."""

from .base import (
    SEGMENTERS,
    Box,
    Segmenter,
    SegmenterConfig,
    build_segmenter,
    frame_points_base,
    validate_boxes,
    workspace_mask,
)

__all__ = ["SEGMENTERS", "Box", "Segmenter", "SegmenterConfig", "build_segmenter", "frame_points_base",
           "validate_boxes", "workspace_mask"]


def __getattr__(name: str):
    # Backends load on first use, like build_segmenter does.
    if name in ("GeometricSegmenter", "TablePlane"):
        from . import geometric

        return getattr(geometric, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
