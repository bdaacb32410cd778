"""Zero-shot scene perception: an RGB-D frame -> class-agnostic object masks -> the scene Γ.

``RGBDFrame`` carries the images and calibration; a ``Segmenter`` (``build_segmenter("geometric")``,
the offline CPU default) gives one mask per object; ``build_scene`` turns masks into base-frame
``SceneObject``s; ``scoring`` compares against the simulator's ground truth.
"""

from .frame import RGBDFrame
from .scene_builder import build_scene, consistent_points
from .segmentation import SEGMENTERS, Segmenter, SegmenterConfig, build_segmenter

__all__ = ["RGBDFrame", "SEGMENTERS", "Segmenter", "SegmenterConfig", "build_scene", "build_segmenter",
           "consistent_points"]
