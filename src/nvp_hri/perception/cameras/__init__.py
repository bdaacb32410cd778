"""RGB-D cameras behind one interface: ``build_camera("sim" | "recording" | "realsense" | "ros" | "rosbag", ...)``."""

from .base import CAMERAS, Camera, build_camera

__all__ = ["CAMERAS", "Camera", "build_camera"]
