"""The result of an analysis: the side to avoid to, the target pixel and its bearing."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np

from .regions import FREE, OBSTACLE, SECTION_NAMES

HFOV_DEG = 62.0  # AR.Drone 2.0 front camera (paper, section 4)
SIDES = ("left", "right", "none")
_LABEL_NAMES = {OBSTACLE: "obstacle", FREE: "free", -1: "unknown"}


def focal_length_px(width: int, hfov_deg: float = HFOV_DEG) -> float:
    """Pinhole focal length (pixels) of a camera ``width`` pixels wide with horizontal FOV ``hfov_deg``."""
    if width <= 0:
        raise ValueError(f"width: {width!r} must be positive")
    if not 0 < hfov_deg < 180:
        raise ValueError(f"hfov_deg: {hfov_deg!r} is outside (0, 180)")
    return (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)


def bearing_deg(x: float, width: int, hfov_deg: float = HFOV_DEG) -> float:
    """Horizontal bearing of image column ``x``, in degrees, positive to the LEFT.

    The sign matches ``Pose.yaw_deg`` (positive yaw turns left), so turning by the bearing points
    the camera at the column. Pinhole model: atan((cx - x) / fx) with cx = (width - 1) / 2, the
    principal point of ``hilrig.world.Camera`` (pixel centres at integer coordinates, as OpenCV's
    keypoints).

    Parameters
    ----------
    x : float
        Column (pixels, 0 = left edge).
    width : int
        Frame width (pixels).
    hfov_deg : float
        Horizontal field of view (degrees).
    """
    fx = focal_length_px(width, hfov_deg)
    return math.degrees(math.atan(((width - 1) / 2.0 - float(x)) / fx))


@dataclasses.dataclass
class Decision:
    """Where to go.

    Attributes
    ----------
    side : {"left", "right", "none"}
        The safe avoidance side; "none" when the frames do not allow a decision (see ``reason``).
    bearing_deg : float or None
        Bearing of ``target_px`` (degrees, positive left); None when side is "none".
    target_px : tuple of float or None
        (x, y) pixel of frame 3 the path goes through (centre of the densest free cluster).
    confidence : float
        In [0, 1]: a score, not a probability (see docs/vision.md).
    reason : str
        One sentence explaining the decision.
    detector : str
        The detector actually used.
    method : str
        "paper" or "baseline".
    points : ndarray, shape (N, 2)
        Frame-3 positions of the tracked points.
    labels : ndarray of int8, shape (N,)
        1 obstacle, 0 free, -1 unknown, after fusion and Table 4.
    sections : ndarray of int8, shape (N,)
        0 left, 1 middle, 2 right.
    timings_ms : dict of str to float
        Time of each stage (milliseconds); "after_frame3" is the decision latency.
    notes : list of str
        Warnings for the user (e.g. SURF unavailable).
    details : dict
        Stage results (reference steps, region ratios, hull, clusters) for reports and drawing.
    shape : tuple of int
        (H, W) of the frames.
    lateral_offset_m : float or None
        The sidestep (m, positive LEFT) that puts the drone in the free corridor beside the
        frontal obstacle (free-space method); None otherwise or when side is "none".
    depth_m, depth_sigma_m : ndarray, shape (N,), or None
        Depth at frame 3 of each point and its standard deviation (m; NaN for rejected points),
        from the expansion cues (free-space method).
    probe_side : {"left", "right", "none"}
        The side the LIDAR may probe when the mission does not take ``side`` (too little
        confidence, or "none"): ``side`` itself, or without one the side no view saw blocked
        (fused method, :func:`groundstation.vision.fused.choose_probe_side`); "none" otherwise.
    """

    side: str
    bearing_deg: float | None
    target_px: tuple | None
    confidence: float
    reason: str
    detector: str
    method: str
    points: np.ndarray
    labels: np.ndarray
    sections: np.ndarray
    timings_ms: dict
    notes: list
    details: dict
    shape: tuple
    lateral_offset_m: float | None = None
    depth_m: np.ndarray | None = None
    depth_sigma_m: np.ndarray | None = None
    probe_side: str = "none"

    def counts(self) -> dict:
        """Number of points of each label."""
        return {name: int((self.labels == code).sum()) for code, name in _LABEL_NAMES.items()}

    def as_dict(self, *, points: bool = True) -> dict:
        """A JSON-ready dict; ``points=False`` leaves out the per-point list."""
        out = {
            "side": self.side,
            "bearing_deg": None if self.bearing_deg is None else round(self.bearing_deg, 3),
            "target_px": None if self.target_px is None else [round(float(v), 1) for v in self.target_px],
            "lateral_offset_m": None if self.lateral_offset_m is None else round(float(self.lateral_offset_m), 3),
            "confidence": round(float(self.confidence), 3),
            "reason": self.reason,
            "probe_side": self.probe_side,
            "detector": self.detector,
            "method": self.method,
            "image_size": [int(self.shape[1]), int(self.shape[0])],
            "timings_ms": {k: round(float(v), 3) for k, v in self.timings_ms.items()},
            "counts": self.counts(),
            "notes": list(self.notes),
            "details": _jsonable(self.details),
        }
        if self.depth_m is not None:
            z = self.depth_m[np.isfinite(self.depth_m)]
            out["depth"] = {"points": int(z.size), "nearest_m": round(float(z.min()), 3) if z.size else None,
                            "median_m": round(float(np.median(z)), 3) if z.size else None}
        if points:
            out["points"] = [
                {"x": round(float(x), 1), "y": round(float(y), 1), "label": _LABEL_NAMES[int(l)],
                 "section": SECTION_NAMES[int(s)]}
                for (x, y), l, s in zip(self.points, self.labels, self.sections)
            ]
            if self.depth_m is not None:
                for p, z, sz in zip(out["points"], self.depth_m, self.depth_sigma_m):
                    p["depth_m"] = round(float(z), 3) if np.isfinite(z) else None
                    p["depth_sigma_m"] = round(float(sz), 3) if np.isfinite(sz) else None
        return out

    def to_json(self, *, points: bool = True, indent=None) -> str:
        """The decision as one JSON object (see :meth:`as_dict`)."""
        return json.dumps(self.as_dict(points=points), indent=indent, allow_nan=False)


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if math.isnan(v):
            return None
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return round(v, 4)
    return value
