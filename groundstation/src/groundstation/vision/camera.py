"""The camera model: intrinsics with radial/tangential distortion, its file, and its calibration.

Keypoints are undistorted with :meth:`CameraModel.undistort_points` before any distance ratio is
taken: barrel distortion shrinks distances towards the frame's edges, so a ratio measured there
would mix the expansion with the lens.

The AR.Drone 2.0 front camera (640x360 stream) defaults, :func:`ardrone2_camera`, are the
calibration published with the tum-vision fork of the ROS driver ardrone_autonomy
(``calibrations/ardrone2_front/ost.ini``): fx 561.999, fy 561.783, cx 307.434, cy 190.144,
k1 -0.50758, k2 0.24911, p1 0.000579, p2 0.000996, k3 0. Each drone's lens differs: calibrate
one's own with ``groundstation calibrate-camera`` (:func:`calibrate_camera`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib

import cv2
import numpy as np

from ..checks import check_points, check_range
from ..errors import VisionError

FILE_FORMAT = "groundstation-camera/1"
# Checkerboard calibration: the inner-corner grid of OpenCV's sample pattern.
DEFAULT_PATTERN = (9, 6)
MIN_VIEWS = 3
MORE_UNDISTORT_STEPS = 10


def _distort_normalised(xy: np.ndarray, dist) -> np.ndarray:
    """OpenCV's plumb-bob model on normalised coordinates (N, 2)."""
    k1, k2, p1, p2, k3 = dist
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    return np.c_[x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                 y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y]


@dataclasses.dataclass(frozen=True)
class CameraModel:
    """Pinhole intrinsics and OpenCV's plumb-bob distortion (k1, k2, p1, p2, k3).

    Attributes
    ----------
    width, height : int
        Image size (pixels) the intrinsics belong to.
    fx, fy, cx, cy : float
        Focal lengths and principal point (pixels; pixel centres at integer coordinates).
    dist : tuple of 5 float
        k1, k2, p1, p2, k3.
    name : str
        Where the numbers come from.
    rms_px : float or None
        Reprojection error of the calibration that produced them (pixels).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    dist: tuple = (0.0, 0.0, 0.0, 0.0, 0.0)
    name: str = "pinhole"
    rms_px: float | None = None

    def __post_init__(self):
        for key in ("width", "height"):
            value = getattr(self, key)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or not 16 <= value <= 16384:
                raise ValueError(f"{key}: expected an integer in [16, 16384], got {value!r}")
        for key in ("fx", "fy"):
            check_range(getattr(self, key), key, 1.0, 1e6)
        check_range(self.cx, "cx", -self.width, 2 * self.width)
        check_range(self.cy, "cy", -self.height, 2 * self.height)
        dist = tuple(float(v) for v in self.dist)
        if len(dist) != 5 or not all(math.isfinite(v) for v in dist):
            raise ValueError(f"dist: expected 5 finite numbers (k1, k2, p1, p2, k3), got {self.dist!r}")
        object.__setattr__(self, "dist", dist)

    @property
    def K(self) -> np.ndarray:
        """The 3x3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def distorted(self) -> bool:
        return any(v != 0.0 for v in self.dist)

    def for_size(self, width: int, height: int) -> "CameraModel":
        """The same lens at another resolution (intrinsics scaled; distortion unchanged)."""
        if (width, height) == (self.width, self.height):
            return self
        sx, sy = width / self.width, height / self.height
        return dataclasses.replace(self, width=int(width), height=int(height), fx=self.fx * sx, fy=self.fy * sy,
                                   cx=(self.cx + 0.5) * sx - 0.5, cy=(self.cy + 0.5) * sy - 0.5)

    def undistort_points(self, points) -> np.ndarray:
        """Pixel positions of ``points`` (N, 2) in the ideal pinhole camera with the same K."""
        p = check_points(points, "points")
        if not self.distorted or len(p) == 0:
            return p.copy()
        xd = np.c_[(p[:, 0] - self.cx) / self.fx, (p[:, 1] - self.cy) / self.fy]
        xu = cv2.undistortPoints(p.reshape(-1, 1, 2), self.K, np.asarray(self.dist)).reshape(-1, 2).astype(np.float64)
        # OpenCV's 5 fixed-point iterations leave ~0.2 px at the corners of a lens as strong as the
        # AR.Drone's (k1 = -0.5): a few more steps of the same correction.
        for _ in range(MORE_UNDISTORT_STEPS):
            xu += xd - _distort_normalised(xu, self.dist)
        return np.c_[self.cx + self.fx * xu[:, 0], self.cy + self.fy * xu[:, 1]]

    def distort_points(self, points) -> np.ndarray:
        """Inverse of :meth:`undistort_points`: ideal pinhole pixels to the camera's pixels."""
        p = check_points(points, "points")
        if not self.distorted or len(p) == 0:
            return p.copy()
        xd = _distort_normalised(np.c_[(p[:, 0] - self.cx) / self.fx, (p[:, 1] - self.cy) / self.fy], self.dist)
        return np.c_[self.cx + self.fx * xd[:, 0], self.cy + self.fy * xd[:, 1]]

    def tangents(self, points) -> np.ndarray:
        """(N, 2): (cx - x) / fx (positive LEFT) and (cy - y) / fy (positive UP) of undistorted pixels."""
        p = np.asarray(points, float).reshape(-1, 2)
        return np.c_[(self.cx - p[:, 0]) / self.fx, (self.cy - p[:, 1]) / self.fy]

    def edge_tangents(self) -> tuple[float, float]:
        """Horizontal tangents (positive left) of the left and right frame edges on the middle row,
        after undistortion: the field of view the free-space map can see."""
        edges = np.array([[-0.5, self.cy], [self.width - 0.5, self.cy]])
        t = self.tangents(self.undistort_points(edges))[:, 0]
        return float(t[0]), float(t[1])

    def as_dict(self) -> dict:
        return {"format": FILE_FORMAT, "name": self.name, "image_size": [self.width, self.height],
                "fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy,
                "dist": {"k1": self.dist[0], "k2": self.dist[1], "p1": self.dist[2], "p2": self.dist[3],
                         "k3": self.dist[4]},
                "rms_px": self.rms_px}


def pinhole_camera(width: int = 640, height: int = 360, hfov_deg: float = 62.0) -> CameraModel:
    """An ideal pinhole camera with horizontal field of view ``hfov_deg`` (the rig's rendering)."""
    check_range(hfov_deg, "hfov_deg", 1.0, 179.0)
    f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    return CameraModel(int(width), int(height), f, f, (width - 1) / 2.0, (height - 1) / 2.0,
                       name=f"pinhole {hfov_deg:g} deg")


def ardrone2_camera(width: int = 640, height: int = 360) -> CameraModel:
    """The AR.Drone 2.0 front camera as calibrated by tum-vision/ardrone_autonomy (module docstring)."""
    base = CameraModel(640, 360, 561.999146, 561.782697, 307.433982, 190.144373,
                       (-0.507580, 0.249110, 0.000579, 0.000996, 0.0),
                       name="ardrone2 (tum-vision/ardrone_autonomy calibrations/ardrone2_front/ost.ini)")
    return base.for_size(int(width), int(height))


CAMERA_NAMES = ("pinhole", "ardrone2")


def save_camera(camera: CameraModel, path) -> None:
    """Write ``camera`` as JSON (read back by :func:`load_camera`)."""
    pathlib.Path(path).write_text(json.dumps(camera.as_dict(), indent=2) + "\n", encoding="utf-8")


def load_camera(path) -> CameraModel:
    """Read a camera file written by ``groundstation calibrate-camera`` / :func:`save_camera`.

    Raises
    ------
    VisionError
        Naming the file and what is wrong with it.
    """
    p = pathlib.Path(path)
    try:
        obj = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise VisionError(f"{p}: no such camera file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise VisionError(f"{p}: cannot read the camera file ({exc})") from None
    except json.JSONDecodeError as exc:
        raise VisionError(f"{p}: not a camera file: invalid JSON at line {exc.lineno}") from None
    if not isinstance(obj, dict) or obj.get("format") != FILE_FORMAT:
        raise VisionError(f"{p}: not a camera file (expected \"format\": \"{FILE_FORMAT}\")")
    try:
        w, h = obj["image_size"]
        d = obj.get("dist", {})
        dist = tuple(float(d.get(k, 0.0)) for k in ("k1", "k2", "p1", "p2", "k3"))
        return CameraModel(int(w), int(h), float(obj["fx"]), float(obj["fy"]), float(obj["cx"]),
                           float(obj["cy"]), dist, str(obj.get("name", p.stem)),
                           None if obj.get("rms_px") is None else float(obj["rms_px"]))
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise VisionError(f"{p}: bad camera file: {exc}") from None


def get_camera(camera, width: int, height: int, hfov_deg: float = 62.0) -> CameraModel:
    """Resolve ``camera`` (None / "pinhole", "ardrone2", a CameraModel or a file path) for a frame size."""
    if camera is None or camera == "pinhole":
        return pinhole_camera(width, height, hfov_deg)
    if camera == "ardrone2":
        return ardrone2_camera(width, height)
    if isinstance(camera, CameraModel):
        return camera.for_size(width, height)
    if isinstance(camera, (str, pathlib.Path)):
        return load_camera(camera).for_size(width, height)
    raise ValueError(f"camera: expected {', '.join(CAMERA_NAMES)}, a CameraModel or a camera file, got {camera!r}")


def find_board(image, pattern=DEFAULT_PATTERN):
    """Sub-pixel inner corners (N, 2) of a checkerboard in ``image``, or None when it is not found."""
    from ._checks import as_gray

    gray = as_gray(image, "image")
    found, corners = cv2.findChessboardCorners(gray, tuple(pattern),
                                               cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not found:
        return None
    corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1),
                               (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4))
    return corners.reshape(-1, 2)


def calibrate_camera(images, *, pattern=DEFAULT_PATTERN, square_m: float = 0.025, names=None,
                     name: str = "calibrated", progress=None):
    """Intrinsics and distortion from views of a checkerboard (``cv2.calibrateCamera``).

    Parameters
    ----------
    images : sequence of ndarray
        Frames of the same camera, each showing the whole board at a different pose (tilted,
        near the corners of the frame: the distortion is measured where the board is seen).
    pattern : (int, int)
        Inner corners per row and per column.
    square_m : float
        Side of a square (metres; only the extrinsics depend on it).
    names : sequence of str, optional
        Names of the images, for the messages.

    Returns
    -------
    camera : CameraModel
    used : list of str
        The images in which the board was found.

    Raises
    ------
    VisionError
        When the board is found in fewer than :data:`MIN_VIEWS` images or the sizes differ.
    """
    pattern = tuple(int(v) for v in pattern)
    if len(pattern) != 2 or min(pattern) < 2:
        raise ValueError(f"pattern: expected two inner-corner counts >= 2, got {pattern!r}")
    check_range(square_m, "square_m", 1e-4, 10.0)
    images = list(images)
    names = list(names) if names is not None else [f"image {i + 1}" for i in range(len(images))]
    grid = np.zeros((pattern[0] * pattern[1], 3), np.float32)
    grid[:, :2] = np.mgrid[0:pattern[0], 0:pattern[1]].T.reshape(-1, 2) * square_m
    obj_pts, img_pts, used, size = [], [], [], None
    for image, label in zip(images, names):
        shape = np.asarray(image).shape[:2]
        if size is None:
            size = shape
        elif shape != size:
            raise VisionError(f"{label} is {shape[1]}x{shape[0]} but the first image is {size[1]}x{size[0]}: "
                              "calibrate one resolution at a time")
        corners = find_board(image, pattern)
        if progress:
            progress(f"{label}: {'board found' if corners is not None else 'no board'}")
        if corners is not None:
            obj_pts.append(grid)
            img_pts.append(corners.astype(np.float32).reshape(-1, 1, 2))
            used.append(label)
    if len(used) < MIN_VIEWS:
        raise VisionError(f"a {pattern[0]}x{pattern[1]} checkerboard was found in {len(used)} of {len(images)} "
                          f"images; at least {MIN_VIEWS} views are needed (check --pattern: inner corners)")
    h, w = size
    rms, k, dist, _, _ = cv2.calibrateCamera(obj_pts, img_pts, (w, h), None, None)
    d = np.asarray(dist, float).ravel()[:5]
    d = np.r_[d, np.zeros(5 - len(d))]
    camera = CameraModel(int(w), int(h), float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]),
                         tuple(d), name, float(rms))
    return camera, used
