"""Frame 3 by optical flow: the verified 1 -> 2 matches followed into frame 3 (pyramidal Lucas-Kanade).

Why not SIFT on frame 3 as the paper does: under the real camera's motion blur (3 to 5 px, a
different direction in every frame) and compression, SIFT finds half as many keypoints in
frame 3, and a track needs its keypoint detected again in every frame; most of the free space
(the far walls) lost its tracks and with them the evidence that it is free. Following the
frame-2 points by their image gradients does not need a second detection, gives sub-pixel
positions, and costs a few milliseconds instead of a full detection: frames 1 and 2 (SIFT, with a
lower contrast threshold since they are processed while the drone flies on) carry the
descriptor matching, frame 3 only the flow.

Each track is kept only if the flow converged, the backward flow from frame 3 returns within
:data:`FB_MAX_PX` of the frame-2 point (a drifting or occluded point fails), and the 1 -> 3 pair
is an inlier of a RANSAC fundamental matrix (see ``matching``).
"""

from __future__ import annotations

import cv2
import numpy as np

WINDOW_PX = 15
PYRAMID_LEVELS = 3
FB_MAX_PX = 0.7
_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 0.03)


def match_gain(gray: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """``gray`` scaled to the mean brightness of ``reference``: the flow assumes constant
    brightness, and the auto-exposure steps between frames (10 % and more) would bend it."""
    m, r = float(gray.mean()), float(reference.mean())
    if m <= 1.0 or abs(r / m - 1.0) < 0.005:
        return gray
    return cv2.convertScaleAbs(gray, alpha=r / m)


def follow(pyr_a, pyr_b, points_a, guess=None, *, fb_max_px: float | None = FB_MAX_PX,
           levels: int = PYRAMID_LEVELS):
    """Follow ``points_a`` of frame a into frame b (pyramidal Lucas-Kanade).

    Parameters
    ----------
    pyr_a, pyr_b : ndarray (H, W) uint8
        The grey frames (OpenCV's Python binding takes no prebuilt pyramid).
    points_a : array_like, shape (N, 2)
        Pixel positions in frame a.
    guess : array_like, shape (N, 2), optional
        Predicted positions in frame b.
    fb_max_px : float or None
        Largest forward-backward error kept (pixels); None: no backward check.
    levels : int
        Pyramid levels used.

    Returns
    -------
    points_b : ndarray, shape (N, 2), float64
    ok : ndarray of bool, shape (N,)
    """
    pa = np.ascontiguousarray(np.asarray(points_a, np.float32).reshape(-1, 1, 2))
    n = len(pa)
    if n == 0:
        return np.zeros((0, 2)), np.zeros(0, bool)
    flags = 0
    pb = None
    if guess is not None:
        pb = np.ascontiguousarray(np.asarray(guess, np.float32).reshape(-1, 1, 2)).copy()
        pb_guess = pb.copy()
        flags = cv2.OPTFLOW_USE_INITIAL_FLOW
    opts = {"winSize": (WINDOW_PX, WINDOW_PX), "maxLevel": levels, "criteria": _CRITERIA}
    pb, st, _ = cv2.calcOpticalFlowPyrLK(pyr_a, pyr_b, pa, pb, flags=flags, **opts)
    ok = st.ravel() == 1
    if fb_max_px is not None:
        # Back from where the forward pass ended, with the same prior displacement reversed, so
        # that both passes search alike.
        back_guess = pb - (pb_guess - pa) if guess is not None else pa.copy()
        back, st2, _ = cv2.calcOpticalFlowPyrLK(pyr_b, pyr_a, pb, back_guess,
                                                flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **opts)
        ok &= (st2.ravel() == 1) & (np.linalg.norm((back - pa).reshape(-1, 2), axis=1) <= fb_max_px)
    h, w = pyr_b.shape[:2]
    q = pb.reshape(-1, 2).astype(np.float64)
    ok &= (q[:, 0] >= 0) & (q[:, 0] <= w - 1) & (q[:, 1] >= 0) & (q[:, 1] <= h - 1)
    return q, ok

# Corners of frame 2 followed to frames 1 and 3 besides the SIFT matches: on a blurred brick wall
# SIFT finds almost nothing, Shi-Tomasi corners (the mortar's crossings) plenty.
MAX_CORNERS = 700
CORNER_QUALITY = 0.005
CORNER_DISTANCE_PX = 7
MIN_FIT_POINTS = 8
FIT_THRESHOLD_PX = 3.0


def corners(gray: np.ndarray, *, exclude=None, max_corners: int = MAX_CORNERS) -> np.ndarray:
    """Shi-Tomasi corners (N, 2) of ``gray``, without those within CORNER_DISTANCE_PX of ``exclude``."""
    found = cv2.goodFeaturesToTrack(gray, max_corners, CORNER_QUALITY, CORNER_DISTANCE_PX, blockSize=5)
    pts = np.zeros((0, 2)) if found is None else found.reshape(-1, 2).astype(np.float64)
    if exclude is not None and len(exclude) and len(pts):
        e = np.asarray(exclude, float)
        d2 = np.subtract.outer(pts[:, 0], e[:, 0]) ** 2 + np.subtract.outer(pts[:, 1], e[:, 1]) ** 2
        pts = pts[d2.min(1) > CORNER_DISTANCE_PX ** 2]
    # A fixed order (row, then column) keeps the result independent of OpenCV's threads.
    return pts[np.lexsort((pts[:, 0], pts[:, 1]))] if len(pts) else pts


def fit_motion(points_a, points_b):
    """The frame-to-frame similarity (2x3, RANSAC) of matched points, or None with too few."""
    a, b = np.asarray(points_a, np.float32), np.asarray(points_b, np.float32)
    if len(a) < MIN_FIT_POINTS:
        return None
    m, inliers = cv2.estimateAffinePartial2D(a, b, method=cv2.RANSAC, ransacReprojThreshold=FIT_THRESHOLD_PX,
                                             maxIters=500, confidence=0.99)
    if m is None or inliers is None or inliers.sum() < MIN_FIT_POINTS:
        return None
    return m


def apply_motion(m, points) -> np.ndarray:
    p = np.asarray(points, float).reshape(-1, 2)
    return p if m is None else p @ m[:, :2].T + m[:, 2]
