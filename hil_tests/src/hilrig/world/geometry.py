"""Poses and the pinhole camera of the drone.

World frame: metres, x forward (the flight direction), y left, z up, floor at z = 0.
Body frame of the drone: the same axes attached to the drone, x along the heading; the front
camera and the LIDAR-Lite v3 both look along body x.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Pose:
    """Position (m) and attitude (degrees) of the drone's camera.

    yaw_deg: positive turns the heading to the left (towards +y), 0 looks along +x.
    pitch_deg: positive raises the nose. roll_deg: positive lowers the right side.
    """

    x: float
    y: float
    z: float
    yaw_deg: float = 0.0
    pitch_deg: float = 0.0
    roll_deg: float = 0.0

    def __post_init__(self):
        for name in ("x", "y", "z", "yaw_deg", "pitch_deg", "roll_deg"):
            value = getattr(self, name)
            if not isinstance(value, (int, float, np.integer, np.floating)) or isinstance(value, (bool, np.bool_)) \
                    or not math.isfinite(value):
                raise ValueError(f"Pose.{name}: expected a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))

    @property
    def position(self) -> np.ndarray:
        return np.array([self.x, self.y, self.z], dtype=np.float64)

    def rotation(self) -> np.ndarray:
        """The 3x3 matrix taking body-frame vectors to world-frame vectors.

        Yaw about z, then pitch about the new y, then roll about the new x (aerospace order);
        the body frame is x forward, y left, z up, so a raised nose is a negative rotation about y.
        """
        cy, sy = math.cos(math.radians(self.yaw_deg)), math.sin(math.radians(self.yaw_deg))
        cp, sp = math.cos(math.radians(-self.pitch_deg)), math.sin(math.radians(-self.pitch_deg))
        cr, sr = math.cos(math.radians(self.roll_deg)), math.sin(math.radians(self.roll_deg))
        rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
        ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
        rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
        return rz @ ry @ rx

    def heading(self) -> np.ndarray:
        """Unit vector of the camera axis (and of the LIDAR beam) in the world frame."""
        return self.rotation()[:, 0]

    def moved(self, **changes) -> "Pose":
        """A copy with some fields changed, e.g. ``pose.moved(x=pose.x + 0.15)``."""
        fields = {k: getattr(self, k) for k in ("x", "y", "z", "yaw_deg", "pitch_deg", "roll_deg")}
        fields.update(changes)
        return Pose(**fields)


@dataclass(frozen=True)
class Camera:
    """Pinhole camera looking along body x: the AR.Drone 2.0 front camera at 640x360.

    Pixel (column u, row v) has its centre at integer coordinates; the optical centre is the
    geometric centre of the image, ``cx = (width - 1) / 2``, ``cy = (height - 1) / 2``, and
    ``fx = fy = (width / 2) / tan(hfov / 2)``, so the left edge of pixel 0 and the right edge of
    pixel width-1 lie exactly at -hfov/2 and +hfov/2.

    psf_sigma_px: the standard deviation of the Gaussian blur of the lens and sensor (pixels);
    it also smooths the staircase of box silhouettes, which would otherwise make false corners.
    flaws: the real camera's lens distortion, vignetting, rolling shutter, motion blur, exposure
    steps and sensor noise (:class:`hilrig.world.flaws.CameraFlaws`); None, the default, is the
    ideal pinhole camera. ``Camera.degraded()`` is the AR.Drone 2.0 front camera.
    """

    width: int = 640
    height: int = 360
    hfov_deg: float = 62.0
    psf_sigma_px: float = 0.6
    flaws: object = None

    @classmethod
    def degraded(cls, **changes) -> "Camera":
        """The default camera with the AR.Drone 2.0 front camera's flaws (``CameraFlaws()``);
        ``changes`` override fields of the flaws, e.g. ``Camera.degraded(exposure_s=0.02)``."""
        from .flaws import CameraFlaws

        return cls(flaws=CameraFlaws(**changes))

    def __post_init__(self):
        for name in ("width", "height"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or not 2 <= value <= 8192:
                raise ValueError(f"Camera.{name}: expected an integer in [2, 8192], got {value!r}")
        if not isinstance(self.hfov_deg, (int, float)) or not 1.0 <= self.hfov_deg <= 170.0:
            raise ValueError(f"Camera.hfov_deg: expected a number in [1, 170], got {self.hfov_deg!r}")
        if not isinstance(self.psf_sigma_px, (int, float)) or not 0.0 <= self.psf_sigma_px <= 10.0:
            raise ValueError(f"Camera.psf_sigma_px: expected a number in [0, 10], got {self.psf_sigma_px!r}")
        if self.flaws is not None:
            from .flaws import CameraFlaws

            if not isinstance(self.flaws, CameraFlaws):
                raise ValueError(f"Camera.flaws: expected a CameraFlaws or None, got {type(self.flaws).__name__}")

    @property
    def fx(self) -> float:
        return (self.width / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)

    @property
    def fy(self) -> float:
        return self.fx

    @property
    def cx(self) -> float:
        return (self.width - 1) / 2.0

    @property
    def cy(self) -> float:
        return (self.height - 1) / 2.0

    @property
    def vfov_deg(self) -> float:
        return math.degrees(2.0 * math.atan((self.height / 2.0) / self.fy))

    @property
    def K(self) -> np.ndarray:
        """The 3x3 intrinsic matrix in OpenCV's convention (pixel centres at integers)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def bearing_deg(self, u: float) -> float:
        """Horizontal angle of image column ``u`` from the camera axis, positive to the left."""
        return -math.degrees(math.atan((u - self.cx) / self.fx))

    def project(self, points, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        """Project world points (N, 3) to pixels; returns ``(uv (N, 2), depth (N,))``.

        Depth is along the optical axis; points with depth <= 0 are behind the camera and their
        pixel coordinates are meaningless.
        """
        pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
        body = (pts - pose.position) @ pose.rotation()
        depth = body[:, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.cx - self.fx * body[:, 1] / depth
            v = self.cy - self.fy * body[:, 2] / depth
        return np.stack([u, v], axis=1), depth


@functools.lru_cache(maxsize=8)
def camera_rays(camera: Camera) -> np.ndarray:
    """Body-frame ray of every pixel, shape (H, W, 3) float64, scaled so that body x = 1.

    With that scale the ray parameter t of a hit is directly the depth along the optical axis.
    """
    u = np.arange(camera.width, dtype=np.float64)
    v = np.arange(camera.height, dtype=np.float64)
    rays = np.empty((camera.height, camera.width, 3), dtype=np.float64)
    rays[..., 0] = 1.0
    rays[..., 1] = -(u[None, :] - camera.cx) / camera.fx
    rays[..., 2] = -(v[:, None] - camera.cy) / camera.fy
    rays.setflags(write=False)
    return rays


@functools.lru_cache(maxsize=8)
def camera_rays32(camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Body-frame y and z of :func:`camera_rays` as float32 (H, W) arrays (x is 1)."""
    rays = camera_rays(camera)
    out = (np.ascontiguousarray(rays[..., 1], np.float32), np.ascontiguousarray(rays[..., 2], np.float32))
    for a in out:
        a.setflags(write=False)
    return out
