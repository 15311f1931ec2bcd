"""The rendered world of the test rig: a room with box obstacles, a pinhole renderer with
ground-truth depth and labels, the LIDAR's true distance, and the paper's scenarios.

World frame: metres, x forward (the flight direction), y left, z up, floor at z = 0.
File format of scenarios and the catalogue: docs/scenarios.md. Command line:
``python -m hilrig.world list`` and ``python -m hilrig.world render SCENARIO --distance 150``.
"""

from .flaws import AutoExposure, CameraFlaws, Motion
from .geometry import Camera, Pose
from .glrender import GLUnavailableError
from .model import Box, Room, World
from .renderer import RenderResult, lidar_distance, ray_distances, raycast, render
from .scenario import (DEFAULT_JITTER, Jitter, Scenario, approach_frames, catalogue, load_scenario,
                       parse_scenario, passable_sides, pose_at_distance)
from .textures import BUNDLED_IMAGES, Surface

__all__ = [
    "Camera", "CameraFlaws", "Motion", "AutoExposure", "GLUnavailableError", "raycast", "Pose", "Box", "Room", "World", "Surface", "Scenario", "RenderResult", "Jitter",
    "DEFAULT_JITTER", "BUNDLED_IMAGES", "render", "lidar_distance", "ray_distances", "load_scenario",
    "parse_scenario", "catalogue", "approach_frames", "passable_sides", "pose_at_distance",
]
