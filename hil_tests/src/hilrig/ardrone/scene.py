"""What the simulated drone sees and hits: the world of ``hilrig.world`` at the drone's pose.

- the front camera image (``hilrig.world.render``, OpenGL) and the LIDAR's true distance
  (``hilrig.world.lidar_distance``), both from the camera's pose: the drone's centre moved forward
  by ``camera_offset_m`` along the heading, with the drone's attitude; with ``camera_flaws`` the
  image has the AR.Drone 2.0 camera's flaws (lens distortion, vignetting, motion blur and rolling
  shutter from the drone's own velocity and yaw rate, auto-exposure steps, sensor noise); ``light``
  scales the scene's brightness (0.6 dim, 1.3 bright) and ``noise_sigma`` adds Gaussian noise of that
  many grey levels, so that a campaign draws the room's light and the sensor's noise per flight;
- collisions of the hull (a vertical cylinder, 0.5 m across and 0.15 m tall by default: the
  AR.Drone 2.0 with its indoor hull is 0.52 x 0.45 m) with the boxes, the walls and the ceiling.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hilrig.world import AutoExposure, Camera, Motion, Pose, World, lidar_distance, load_scenario, raycast, render

from .dynamics import DroneState


# Anisotropic filtering of the simulated camera in real time: on llvmpipe (no GPU) 16x costs
# about three times the fragment work of trilinear filtering alone (docs/benchmarks/simdrone.md),
# which the 30 fps budget beside the ground station cannot pay; the offline frames
# (approach_frames, the vision benchmark) use 16x.
REALTIME_ANISOTROPY = 1.0
# "gl": hilrig.world.render; "raycast": the former numpy renderer, kept for the benchmark's comparison
RENDERERS = ("gl", "raycast")


def _clamp(v: float, limit: float) -> float:
    return max(-limit, min(limit, float(v))) if math.isfinite(v) else 0.0


@dataclass(frozen=True)
class Hull:
    radius_m: float = 0.25
    height_m: float = 0.15


@dataclass(frozen=True)
class Collision:
    what: str  # "box 2 (name)", "wall_front", "ceiling"...
    x: float
    y: float
    z: float


@dataclass(frozen=True)
class StartPose:
    x: float = 1.0
    y: float = 0.0
    z: float = 1.0  # the flight height: where a take-off ends
    yaw_deg: float = 0.0


class Scene:
    """The world, the start pose, and the three queries the simulator makes of them."""

    def __init__(self, world=None, start: StartPose = StartPose(), *, camera_offset_m: float = 0.15,
                 hull: Hull = Hull(), name: str = "empty room", camera_flaws: bool | dict = False,
                 anisotropy: float = REALTIME_ANISOTROPY, seed: int = 0, renderer: str = "gl",
                 msaa: bool = True, light: float = 1.0, noise_sigma: float = 0.0):
        if renderer not in RENDERERS:
            raise ValueError(f"renderer: {renderer!r} is not one of {', '.join(RENDERERS)}")
        if renderer == "raycast" and camera_flaws:
            raise ValueError("renderer: the reference ray caster has no camera flaws (use renderer 'gl')")
        self.renderer = renderer
        self.world = world if world is not None else World()
        self.start = start
        self.camera_offset_m = camera_offset_m
        self.hull = hull
        self.name = name
        # camera_flaws: True for the AR.Drone 2.0's (CameraFlaws()), or a dict of CameraFlaws fields to change
        if isinstance(camera_flaws, dict):
            try:
                self.camera = Camera.degraded(**camera_flaws)
            except TypeError as exc:   # a field CameraFlaws does not have
                raise ValueError(f"camera_flaws: {exc}") from None
        elif isinstance(camera_flaws, bool):
            self.camera = Camera.degraded() if camera_flaws else Camera()
        else:
            raise ValueError(f"camera_flaws: expected True, False or a dict of CameraFlaws fields, got {camera_flaws!r}")
        self.anisotropy = anisotropy
        self.msaa = msaa
        if isinstance(light, bool) or not isinstance(light, (int, float)) or not 0.05 <= light <= 5.0:
            raise ValueError(f"light: expected a number in [0.05, 5], got {light!r}")
        if isinstance(noise_sigma, bool) or not isinstance(noise_sigma, (int, float)) or not 0.0 <= noise_sigma <= 50.0:
            raise ValueError(f"noise_sigma: expected a number of grey levels in [0, 50], got {noise_sigma!r}")
        self.light = float(light)
        self.noise_sigma = float(noise_sigma)
        flawed = self.camera.flaws is not None
        self._exposure = AutoExposure() if flawed else None
        self._rng = np.random.default_rng(seed) if flawed or noise_sigma > 0 else None
        self._exposure_settled = False

    @classmethod
    def load(cls, scenario: str | None, **kwargs) -> "Scene":
        """A scenario file or catalogue name (``hilrig.world.load_scenario``), or the empty room."""
        if scenario is None:
            return cls(**kwargs)
        sc = load_scenario(scenario)
        start = StartPose(sc.start.x, sc.start.y, sc.start.z, sc.start.yaw_deg)
        return cls(sc.world, start, name=str(scenario), **kwargs)

    # --- geometry ----------------------------------------------------------------------------
    def room_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(self.world.room.lo, float), np.asarray(self.world.room.hi, float)

    def camera_pose(self, s: DroneState):
        c, sn = math.cos(math.radians(s.yaw_deg)), math.sin(math.radians(s.yaw_deg))
        x, y = s.x + self.camera_offset_m * c, s.y + self.camera_offset_m * sn
        # The image cannot be taken at the floor itself; a landed drone's camera is ~5 cm up.
        z = max(s.z, 0.05)
        return Pose(float(x), float(y), float(z), float(s.yaw_deg), float(s.pitch_deg), float(s.roll_deg))

    def image(self, s: DroneState) -> np.ndarray:
        """(360, 640, 3) uint8 BGR from the drone's front camera (one frame of a sequence: with the
        camera's flaws, the auto-exposure carries over to the next call)."""
        pose = self.camera_pose(s)
        look = {"light": self.light, "noise_sigma": self.noise_sigma, "rng": self._rng}
        if self.renderer == "raycast":
            return raycast(self.world, pose, self.camera, **look).image
        if self.camera.flaws is None:
            return render(self.world, pose, self.camera, anisotropy=self.anisotropy, msaa=self.msaa, truth=False,
                          **look).image
        motion = Motion(vx=_clamp(s.vx, 50.0), vy=_clamp(s.vy, 50.0), vz=_clamp(s.vz, 50.0),
                        yaw_rate_deg_s=_clamp(s.yaw_rate_deg_s, 2000.0))
        if not self._exposure_settled:  # the camera was on before the first frame
            probe = render(self.world, pose, self.camera, anisotropy=1.0, msaa=False, truth=False, light=self.light)
            self._exposure.settle(float(np.mean(probe.image)), self.camera.flaws)
            self._exposure_settled = True
        return render(self.world, pose, self.camera, motion=motion, exposure=self._exposure,
                      anisotropy=self.anisotropy, msaa=self.msaa, truth=False, **look).image

    def warm_up(self) -> None:
        """Build the world's GL buffers and textures now (seconds on a loaded machine), so that the
        first capture of a flight does not stall while the ground station connects."""
        if self.renderer == "gl":
            state = DroneState(x=self.start.x, y=self.start.y, z=self.start.z, yaw_deg=self.start.yaw_deg)
            render(self.world, self.camera_pose(state), self.camera, anisotropy=self.anisotropy, msaa=self.msaa,
                   truth=False)

    def lidar_m(self, s: DroneState) -> float:
        return float(lidar_distance(self.world, self.camera_pose(s)))

    def collision(self, s: DroneState) -> Collision | None:
        """The first surface the hull touches at this state, or None."""
        r, h = self.hull.radius_m, self.hull.height_m
        bottom, top = s.z, s.z + h
        lo, hi = self.room_bounds()
        walls = (("wall_back", s.x - r < lo[0]), ("wall_front", s.x + r > hi[0]),
                 ("wall_right", s.y - r < lo[1]), ("wall_left", s.y + r > hi[1]),
                 ("ceiling", top > hi[2]))
        for name, hit in walls:
            if hit:
                return Collision(name, s.x, s.y, s.z)
        for i, box in enumerate(self.world.boxes):
            bx, by, bz = box.position
            sx, sy, sz = box.size
            if top <= bz or bottom >= bz + sz:
                continue
            # The drone's centre in the box's frame; the nearest point of the footprint rectangle.
            c, sn = math.cos(math.radians(box.yaw_deg)), math.sin(math.radians(box.yaw_deg))
            dx, dy = s.x - bx, s.y - by
            lx, ly = c * dx + sn * dy, -sn * dx + c * dy
            nx = min(max(lx, -sx / 2), sx / 2)
            ny = min(max(ly, -sy / 2), sy / 2)
            if (lx - nx) ** 2 + (ly - ny) ** 2 < r * r:
                label = f"box {i}" + (f" ({box.name})" if getattr(box, "name", "") else "")
                return Collision(label, s.x, s.y, s.z)
        return None
