"""The cruise watch: what the camera sees in the hull's way that the LIDAR's thin beam misses.

The LIDAR-Lite's beam is a few centimetres wide; the drone with its hull is 52 cm wide. An
obstacle whose edge lies in the hull's width but beside the beam sends no TRIGGER: the paper's
method never sees it, and the drone clips it with the hull (a slalom's third box, the take-off
heading 2 degrees off, did exactly that). While cruising the camera sees it, and the expansion
that the decision uses tells how near it is: corners followed from frame to frame
(``tracking.follow``) at known forward steps (the navdata odometry) give each point its depth
(``depth.estimate_depths``, the same neighbour-ratio cue as the decision), and the points nearer
than the watch range, at the drone's height, inside the hull's width with its margin, are what
lies in the way.

Plain functions (``corridor_sighting``) and one small stateful class (:class:`CruiseWatch`,
the tracks of the last three frames); no I/O.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ._checks import as_gray
from ._threads import single_threaded
from .camera import get_camera
from .depth import estimate_depths
from .freespace import ALTITUDE_M, point_roles
from .tracking import corners, follow, match_gain

# Depth from the last three frames (the mission takes one each MissionConfig.watch_step_m, 15 cm, flown).
# Fewer followed tracks than this: new corners are added (away from the tracks kept).
MIN_TRACKS = 250
MAX_CORNERS = 500
# Obstacle points a sighting needs (fewer are noise: one wrong match, a blinking highlight).
MIN_POINTS = 4
# Steps under these (m) say nothing about depth: no sighting (the drone barely moved).
MIN_STEP13_M = 0.15
MIN_STEP23_M = 0.06


@dataclasses.dataclass(frozen=True)
class Sighting:
    """What the watch saw in the hull's way in its newest frame.

    Attributes
    ----------
    blocked : bool
        Enough obstacle points in the corridor to act on (``min_points``).
    points : int
        Obstacle points inside the corridor (nearer than ``within_m``, at the drone's height,
        laterally within ``half_width_m`` of the camera's axis).
    nearest_m : float or None
        Depth of the nearest of them (its lower quartile over those points; None without points).
    left_m, right_m : float or None
        Lateral extent of those points at their depth (m, positive left of the camera's axis):
        the leftmost and the rightmost. Both negative: everything lies to the right of the beam.
    tracks : int
        Points with a depth this frame (the watch's evidence; 0: it saw nothing at all).
    step13_m, step23_m : float
        The forward steps the depth rests on.
    """

    blocked: bool
    points: int
    nearest_m: float | None
    left_m: float | None
    right_m: float | None
    tracks: int
    step13_m: float
    step23_m: float


def corridor_sighting(tangents, depth_m, depth_sigma_m=None, *, half_width_m: float, within_m: float,
                      altitude_m: float = ALTITUDE_M, min_points: int = MIN_POINTS, step13_m: float = 0.0,
                      step23_m: float = 0.0) -> Sighting:
    """The obstacle points of one frame that lie in the hull's way.

    Parameters
    ----------
    tangents : ndarray, shape (N, 2)
        Horizontal (positive left) and vertical (positive up) tangents of the points (undistorted).
    depth_m : ndarray, shape (N,)
        Their depth (m); NaN for rejected points.
    depth_sigma_m : ndarray, shape (N,), optional
        Depth uncertainty: a point must be nearer than ``within_m`` by more than it (see
        ``freespace.point_roles``), and one this uncertain counts for nothing.
    half_width_m : float
        Half the width that must stay free: the hull's half width and a margin.
    within_m : float
        Depth (m) within which a point is in the way (beyond it, the triggers will see it in time).
    altitude_m : float
        Height band (m, either side of the camera's height) of what the hull can touch.
    min_points : int
        Points a blocked sighting needs.
    step13_m, step23_m : float
        The forward steps the depths rest on (reported).

    Returns
    -------
    Sighting
    """
    if not half_width_m > 0 or not within_m > 0:
        raise ValueError(f"half_width_m, within_m: {half_width_m}, {within_m} must be > 0")
    t = np.asarray(tangents, float).reshape(-1, 2)
    z = np.asarray(depth_m, float).reshape(-1)
    if len(t) != len(z):
        raise ValueError(f"tangents, depth_m: {len(t)} and {len(z)} points")
    obstacle, _ = point_roles(t, z, pass_depth_m=within_m, altitude_m=altitude_m, depth_sigma_m=depth_sigma_m)
    lateral = t[:, 0] * np.where(np.isfinite(z), z, 0.0)
    inside = obstacle & (np.abs(lateral) <= half_width_m)
    n = int(inside.sum())
    tracks = int(np.isfinite(z).sum())
    if n == 0:
        return Sighting(False, 0, None, None, None, tracks, float(step13_m), float(step23_m))
    zi, li = z[inside], lateral[inside]
    return Sighting(n >= min_points, n, float(np.percentile(zi, 25)), float(li.max()), float(li.min()), tracks,
                    float(step13_m), float(step23_m))


class CruiseWatch:
    """Corners followed through the cruise's frames, a :class:`Sighting` from every third on.

    Parameters
    ----------
    camera : None, "pinhole", "ardrone2" or CameraModel
        The camera the points are undistorted with (as the decision's ``Analyzer``).
    hfov_deg : float
        Horizontal field of view of a pinhole ``camera`` (None or "pinhole").

    Feed it with :meth:`add` (a frame and the odometry's forward position when it was taken);
    :meth:`reset` when the straight flight ends (a stop, a turn, a manoeuvre): the tracks of
    the frames before say nothing about the next ones.
    """

    def __init__(self, camera=None, *, hfov_deg: float = 62.0):
        self.camera, self.hfov_deg = camera, hfov_deg
        self.reset()

    def reset(self) -> None:
        self._gray = None
        self._xs: list = []
        self._tracks = np.zeros((0, 3, 2))   # positions in the last three frames (NaN: not there yet)

    @property
    def frames(self) -> int:
        """Frames of the current straight flight (at most three are kept)."""
        return len(self._xs)

    def add(self, frame, x_m: float, *, half_width_m: float, within_m: float,
            altitude_m: float = ALTITUDE_M) -> Sighting | None:
        """Follow the tracks into ``frame`` taken at forward position ``x_m`` (m); the sighting of
        the hull's way once three frames are in (None before, or when the steps are too short).

        Raises ValueError for a frame that is not an image or a position that goes backwards.
        """
        gray = as_gray(frame, "frame")
        x = float(x_m)
        if not np.isfinite(x):
            raise ValueError(f"x_m: {x_m!r} is not a finite position")
        if self._xs and x < self._xs[-1] - 1e-6:
            raise ValueError(f"x_m: {x:.3f} m is behind the previous frame's {self._xs[-1]:.3f} m (reset first)")
        if self._gray is not None and gray.shape != self._gray.shape:
            self.reset()
        tracks = self._tracks
        if self._gray is not None and len(tracks):
            gray = match_gain(gray, self._gray)
            moved, ok = follow(self._gray, gray, tracks[:, 2])
            tracks = np.concatenate([tracks[ok][:, 1:], moved[ok][:, None, :]], axis=1)
        else:
            tracks = np.zeros((0, 3, 2))
        if len(tracks) < MIN_TRACKS:
            fresh = corners(gray, exclude=tracks[:, 2] if len(tracks) else None, max_corners=MAX_CORNERS)
            new = np.full((len(fresh), 3, 2), np.nan)
            new[:, 2] = fresh
            tracks = np.concatenate([tracks, new])
        self._gray, self._tracks = gray, tracks
        self._xs = (self._xs + [x])[-3:]
        if len(self._xs) < 3:
            return None
        step13, step23 = self._xs[2] - self._xs[0], self._xs[2] - self._xs[1]
        if step13 < MIN_STEP13_M or step23 < MIN_STEP23_M:
            return None
        full = np.isfinite(tracks).all(axis=(1, 2))
        p = tracks[full]
        h, w = gray.shape
        cam = get_camera(self.camera, w, h, self.hfov_deg)
        if len(p) < 3:
            return corridor_sighting(np.zeros((0, 2)), np.zeros(0), half_width_m=half_width_m, within_m=within_m,
                                     altitude_m=altitude_m, step13_m=step13, step23_m=step23)
        p1, p2, p3 = (cam.undistort_points(p[:, i]) for i in range(3))
        with single_threaded():   # a few hundred points: waking BLAS threads costs more than the work
            est = estimate_depths(p1, p2, p3, step13_m=step13, step23_m=step23)
        return corridor_sighting(cam.tangents(p3), est.depth_m, est.depth_sigma_m, half_width_m=half_width_m,
                                 within_m=within_m, altitude_m=altitude_m, step13_m=step13, step23_m=step23)
