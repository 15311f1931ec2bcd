"""The AR.Drone 2.0 front camera's flaws: what makes a real frame harder than a clean render.

:class:`CameraFlaws` is an option of :class:`~hilrig.world.geometry.Camera` (``Camera(flaws=...)``,
or ``Camera.degraded()`` for the AR.Drone 2.0 defaults). The renderer applies, in the order light
takes through a camera:

1. rolling shutter and motion blur: the sensor's rows are exposed one after another over
   ``readout_s``, each for ``exposure_s``; with a :class:`Motion` the scene is rendered at
   ``blur_subframes`` poses across each row's exposure and averaged, in ``shutter_bands`` bands of
   rows each with its own time;
2. radial and tangential lens distortion (OpenCV's k1, k2, p1, p2): the view is rendered wider
   than the image, then remapped with ``cv2.remap``;
3. the lens's blur (``Camera.psf_sigma_px``) and vignetting, ``1 + vignette_k2 r**2 + vignette_k4 r**4``
   with r the distance from the optical centre in units of the focal length;
4. the exposure gain of :class:`AutoExposure` (a state kept across frames: its steps are what
   a real camera shows between frames when the light changes);
5. sensor noise: shot noise, variance ``shot_noise_dn * signal``, and read noise of
   ``read_noise_dn`` grey levels; then rounding to 8 bits.

Where every default comes from: docs/scenarios.md, "The camera's flaws".
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

# Published calibration of an AR.Drone 2.0 front camera at 640x360 (tum-vision/ardrone_autonomy,
# calibrations/ardrone2_front/ost.ini, OpenCV plumb-bob model).
ARDRONE2_K1, ARDRONE2_K2 = -0.507580, 0.249110
ARDRONE2_P1, ARDRONE2_P2 = 0.000579, 0.000996


def _finite(value, name, lo, hi):
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) \
            or not lo <= value <= hi:
        raise ValueError(f"{name}: expected a number in [{lo}, {hi}], got {value!r}")
    return float(value)


def _count(value, name, lo, hi):
    if not isinstance(value, int) or isinstance(value, bool) or not lo <= value <= hi:
        raise ValueError(f"{name}: expected an integer in [{lo}, {hi}], got {value!r}")
    return value


@dataclass(frozen=True)
class CameraFlaws:
    """What a real camera adds to the pinhole picture (defaults: AR.Drone 2.0 front camera).

    k1, k2, p1, p2: OpenCV distortion coefficients on normalised coordinates.
    vignette_k2, vignette_k4: relative illumination ``1 + k2 r**2 + k4 r**4`` (r in focal lengths).
    exposure_s: exposure time of each row (s); readout_s: time from the first row's exposure to
    the last's (s), the rolling-shutter skew. blur_subframes: poses rendered across an exposure;
    shutter_bands: bands of rows with their own time.
    read_noise_dn: read noise, grey levels; shot_noise_dn: shot-noise variance per grey level of
    signal (grey levels), so sigma = sqrt(read**2 + shot * signal).
    ae_target: mean grey level auto-exposure aims at; ae_step: its gain step (a factor);
    ae_tolerance: relative error of the mean it accepts without stepping.
    """

    k1: float = ARDRONE2_K1
    k2: float = ARDRONE2_K2
    p1: float = ARDRONE2_P1
    p2: float = ARDRONE2_P2
    vignette_k2: float = -0.30
    vignette_k4: float = 0.05
    exposure_s: float = 0.010
    readout_s: float = 0.025
    blur_subframes: int = 4
    shutter_bands: int = 12
    read_noise_dn: float = 1.5
    shot_noise_dn: float = 0.04
    ae_target: float = 110.0
    ae_step: float = 2.0 ** (1.0 / 6.0)
    ae_tolerance: float = 0.12

    def __post_init__(self):
        for name in ("k1", "k2", "p1", "p2"):
            _finite(getattr(self, name), f"CameraFlaws.{name}", -2.0, 2.0)
        _finite(self.vignette_k2, "CameraFlaws.vignette_k2", -1.0, 1.0)
        _finite(self.vignette_k4, "CameraFlaws.vignette_k4", -1.0, 1.0)
        _finite(self.exposure_s, "CameraFlaws.exposure_s", 0.0, 0.1)
        _finite(self.readout_s, "CameraFlaws.readout_s", 0.0, 0.1)
        _count(self.blur_subframes, "CameraFlaws.blur_subframes", 1, 16)
        _count(self.shutter_bands, "CameraFlaws.shutter_bands", 1, 64)
        _finite(self.read_noise_dn, "CameraFlaws.read_noise_dn", 0.0, 50.0)
        _finite(self.shot_noise_dn, "CameraFlaws.shot_noise_dn", 0.0, 5.0)
        _finite(self.ae_target, "CameraFlaws.ae_target", 1.0, 254.0)
        _finite(self.ae_step, "CameraFlaws.ae_step", 1.0, 4.0)
        _finite(self.ae_tolerance, "CameraFlaws.ae_tolerance", 0.0, 1.0)

    @property
    def distorted(self) -> bool:
        return any(getattr(self, n) != 0.0 for n in ("k1", "k2", "p1", "p2"))

    @property
    def coefficients(self) -> np.ndarray:
        return np.array([self.k1, self.k2, self.p1, self.p2], np.float64)


@dataclass(frozen=True)
class Motion:
    """The camera's motion during a frame: world velocity (m/s) and attitude rates (degrees/s)."""

    vx: float = 0.0
    vy: float = 0.0
    vz: float = 0.0
    yaw_rate_deg_s: float = 0.0
    pitch_rate_deg_s: float = 0.0
    roll_rate_deg_s: float = 0.0

    def __post_init__(self):
        for name in ("vx", "vy", "vz"):
            object.__setattr__(self, name, _finite(getattr(self, name), f"Motion.{name}", -50.0, 50.0))
        for name in ("yaw_rate_deg_s", "pitch_rate_deg_s", "roll_rate_deg_s"):
            object.__setattr__(self, name, _finite(getattr(self, name), f"Motion.{name}", -2000.0, 2000.0))

    @property
    def still(self) -> bool:
        return not any((self.vx, self.vy, self.vz, self.yaw_rate_deg_s, self.pitch_rate_deg_s, self.roll_rate_deg_s))

    def pose_at(self, pose, dt: float):
        """``pose`` moved on by ``dt`` seconds of this motion (constant over a frame)."""
        return pose.moved(x=pose.x + self.vx * dt, y=pose.y + self.vy * dt, z=pose.z + self.vz * dt,
                          yaw_deg=pose.yaw_deg + self.yaw_rate_deg_s * dt,
                          pitch_deg=pose.pitch_deg + self.pitch_rate_deg_s * dt,
                          roll_deg=pose.roll_deg + self.roll_rate_deg_s * dt)


class AutoExposure:
    """The camera's exposure gain across frames: it steps by ``ae_step`` when a frame's mean grey
    level is off ``ae_target`` by more than ``ae_tolerance``, at most one step a frame.

    A fresh instance starts at gain 1.0 (converged for the nominal light 1.0 on a typical scene);
    pass the same instance to every :func:`~hilrig.world.render` of a sequence.
    """

    def __init__(self, gain: float = 1.0, *, min_gain: float = 0.25, max_gain: float = 8.0):
        self.gain = _finite(gain, "gain", min_gain, max_gain)
        self.min_gain = min_gain
        self.max_gain = max_gain
        self.steps = 0  # steps taken so far (signed: + brighter)

    def settle(self, mean_grey: float, flaws: CameraFlaws, frames: int = 60) -> None:
        """Run the steps ``frames`` frames of a still scene would take, from a frame whose mean
        grey level at the current gain was ``mean_grey`` (the mean follows the gain, unsaturated)."""
        mean_per_gain = mean_grey / self.gain
        for _ in range(frames):
            before = self.gain
            self.update(mean_per_gain * self.gain, flaws)
            if self.gain == before:
                break

    def update(self, mean_grey: float, flaws: CameraFlaws) -> None:
        """Adjust the gain after a frame whose mean grey level was ``mean_grey``."""
        error = (mean_grey - flaws.ae_target) / flaws.ae_target
        if error < -flaws.ae_tolerance and self.gain * flaws.ae_step <= self.max_gain:
            self.gain *= flaws.ae_step
            self.steps += 1
        elif error > flaws.ae_tolerance and self.gain / flaws.ae_step >= self.min_gain:
            self.gain /= flaws.ae_step
            self.steps -= 1


@dataclass(frozen=True)
class SourceView:
    """The pinhole view rendered before distortion: size and intrinsics (pixel centres at integers)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float


@functools.lru_cache(maxsize=8)
def distortion_maps(camera) -> tuple[SourceView, np.ndarray, np.ndarray]:
    """The wider pinhole view to render and the ``cv2.remap`` maps from it to the distorted image.

    For each pixel of the distorted image, the undistorted normalised coordinates (the inverse of
    the lens model, by ``cv2.undistortPoints``, iterated to 1e-10) give the source pixel at the same focal length.
    """
    flaws = camera.flaws
    w, h = camera.width, camera.height
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)
    undist = cv2.undistortPoints(pts, camera.K, flaws.coefficients, criteria=criteria).reshape(h, w, 2)
    margin = 2.0  # pixels beyond the farthest source sample, for the bilinear lookup
    half_w = float(np.abs(undist[..., 0]).max()) * camera.fx + margin
    half_h = float(np.abs(undist[..., 1]).max()) * camera.fy + margin
    sw = max(w, 2 * int(math.ceil(half_w)) + (w % 2))
    sh = max(h, 2 * int(math.ceil(half_h)) + (h % 2))
    view = SourceView(sw, sh, camera.fx, camera.fy, (sw - 1) / 2.0, (sh - 1) / 2.0)
    map_x = (view.cx + camera.fx * undist[..., 0]).astype(np.float32)
    map_y = (view.cy + camera.fy * undist[..., 1]).astype(np.float32)
    for m in (map_x, map_y):
        m.setflags(write=False)
    return view, map_x, map_y


@functools.lru_cache(maxsize=8)
def vignette_map(camera) -> np.ndarray:
    """(H, W, 1) float32 relative illumination of each pixel of ``camera`` (1 at the centre)."""
    f = camera.flaws
    u = (np.arange(camera.width, dtype=np.float32) - camera.cx) / camera.fx
    v = (np.arange(camera.height, dtype=np.float32) - camera.cy) / camera.fy
    r2 = u[None, :] ** 2 + v[:, None] ** 2
    out = np.clip(1.0 + f.vignette_k2 * r2 + f.vignette_k4 * r2 * r2, 0.05, 2.0).astype(np.float32)[..., None]
    out.setflags(write=False)
    return out


def shutter_times(flaws: CameraFlaws, rows: int, centre_row: float, row_pitch: float) -> list:
    """(first row, end row, time offset s) of each rolling-shutter band of a ``rows``-row view.

    Row r is read at ``(r - centre_row) * row_pitch`` seconds from the frame's time (the centre
    row's); ``row_pitch`` is the readout time per row of the output image.
    """
    n = max(1, min(flaws.shutter_bands, rows)) if flaws.readout_s > 0 else 1
    edges = np.linspace(0, rows, n + 1).round().astype(int)
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        mid = (a + b - 1) / 2.0
        out.append((int(a), int(b), float((mid - centre_row) * row_pitch) if n > 1 else 0.0))
    return out


def subframe_offsets(flaws: CameraFlaws) -> list:
    """Time offsets (s) of the poses averaged across one row's exposure (centred on it)."""
    m = flaws.blur_subframes if flaws.exposure_s > 0 else 1
    return [((k + 0.5) / m - 0.5) * flaws.exposure_s for k in range(m)]


def add_sensor_noise(colour: np.ndarray, flaws: CameraFlaws, rng, normal) -> None:
    """Shot and read noise, in place, on the (H, W, 3) float32 ``colour`` (grey levels).

    ``normal(rng, shape)`` draws standard normal float32 samples; one draw per pixel is shared by
    the three channels (a grey sensor's noise: what the detector sees), scaled by the local signal.
    """
    signal = cv2.cvtColor(np.maximum(colour, 0.0), cv2.COLOR_BGR2GRAY)
    sigma = np.sqrt(np.float32(flaws.read_noise_dn ** 2) + np.float32(flaws.shot_noise_dn) * signal)
    colour += (normal(rng, signal.shape) * sigma)[..., None]
