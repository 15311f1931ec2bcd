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
# OpenCV's Lucas-Kanade is not symmetric left to right: near a border the same point is followed
# or lost depending on which side the border is (the window leaving the picture at a coarse
# pyramid level is handled differently). On the catalogue's frontal-3 every one of the 39 pairs
# within 40 px of the left edge was lost (their band went "unknown", the left side "not free")
# while 36 of 36 survived in the mirrored frames: a left/right asymmetry of the whole decision.
# Padding the frames does not cure it (replicated edges are stripes the flow slides along: the
# right edge's points then diverge). So the points of the left half are followed in the frames
# flipped left to right: every point is followed as a right-half point, and a
# picture and its mirror image get mirrored tracks exactly.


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
    pa = np.asarray(points_a, np.float64).reshape(-1, 2)
    n = len(pa)
    if n == 0:
        return np.zeros((0, 2)), np.zeros(0, bool)
    g = None if guess is None else np.asarray(guess, np.float64).reshape(-1, 2)
    h, w = pyr_b.shape[:2]
    q = np.zeros((n, 2))
    ok = np.zeros(n, bool)
    left = pa[:, 0] < (w - 1) / 2.0
    for half, flip in ((~left, False), (left, True)):
        if not half.any():
            continue
        a_pts, g_pts = pa[half].copy(), None if g is None else g[half].copy()
        img_a, img_b = pyr_a, pyr_b
        if flip:
            img_a, img_b = cv2.flip(pyr_a, 1), cv2.flip(pyr_b, 1)
            a_pts[:, 0] = (w - 1) - a_pts[:, 0]
            if g_pts is not None:
                g_pts[:, 0] = (w - 1) - g_pts[:, 0]
        qb, okb = _follow_once(img_a, img_b, a_pts, g_pts, fb_max_px, levels)
        if flip:
            qb[:, 0] = (w - 1) - qb[:, 0]
        q[half], ok[half] = qb, okb
    ok &= (q[:, 0] >= 0) & (q[:, 0] <= w - 1) & (q[:, 1] >= 0) & (q[:, 1] <= h - 1)
    return q, ok


def _follow_once(img_a, img_b, points_a, guess, fb_max_px, levels):
    pa = np.ascontiguousarray(np.asarray(points_a, np.float32).reshape(-1, 1, 2))
    flags = 0
    pb = pb_guess = None
    if guess is not None:
        pb = np.ascontiguousarray(np.asarray(guess, np.float32).reshape(-1, 1, 2)).copy()
        pb_guess = pb.copy()
        flags = cv2.OPTFLOW_USE_INITIAL_FLOW
    opts = {"winSize": (WINDOW_PX, WINDOW_PX), "maxLevel": levels, "criteria": _CRITERIA}
    pb, st, _ = cv2.calcOpticalFlowPyrLK(img_a, img_b, pa, pb, flags=flags, **opts)
    ok = st.ravel() == 1
    if fb_max_px is not None:
        # Back from where the forward pass ended, with the same prior displacement reversed, so
        # that both passes search alike. Only the points the forward pass followed: a lost one
        # stays lost whatever its way back, and Lucas-Kanade follows each point on its own (the
        # same result in any company), so this saves their flow and changes nothing.
        back_guess = pb - (pb_guess - pa) if guess is not None else pa.copy()
        followed = np.flatnonzero(ok)
        if len(followed):
            back, st2, _ = cv2.calcOpticalFlowPyrLK(img_b, img_a, np.ascontiguousarray(pb[followed]),
                                                    np.ascontiguousarray(back_guess[followed]),
                                                    flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **opts)
            ok[followed] = (st2.ravel() == 1) & (
                np.linalg.norm((back - pa[followed]).reshape(-1, 2), axis=1) <= fb_max_px)
    return pb.reshape(-1, 2).astype(np.float64), ok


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


# The tracks followed into frame 3 are capped by spatial bucketing: at most BUCKET_POINTS per
# BUCKET_PX square of frame 2. A well-textured frontal box alone gave 1500 tracks, most of them on
# the box, and the flow and the neighbour search after frame 3 grow with the count (the decision
# took 1.6x SIFT on that frame); the cap keeps every region's evidence (a far wall's sparse points
# are all kept) while thinning the dense ones.
BUCKET_PX = 32
BUCKET_POINTS = 3
# Points closer than this (pixels) are one point.
DUPLICATE_PX = 1.5


def trackability(gray: np.ndarray, points) -> np.ndarray:
    """Shi-Tomasi score of each point: the smaller eigenvalue of the image's structure tensor
    there (5 px blocks). What Lucas-Kanade needs: a large-scale SIFT blob's flat centre scores
    low and is seldom followed, a corner scores high."""
    p = np.asarray(points, float).reshape(-1, 2)
    if not len(p):
        return np.zeros(0)
    eig = cv2.cornerMinEigenVal(gray, 5)
    h, w = eig.shape
    xi = np.clip(np.round(p[:, 0]).astype(int), 0, w - 1)
    yi = np.clip(np.round(p[:, 1]).astype(int), 0, h - 1)
    return eig[yi, xi].astype(np.float64)


def bucket(points, shape, *, score=None, cell_px: int = BUCKET_PX, per_cell: int = BUCKET_POINTS) -> np.ndarray:
    """Indices of the points kept by spatial bucketing, in their original order.

    Parameters
    ----------
    points : array_like, shape (N, 2)
        Pixel positions.
    shape : tuple of int
        (H, W) of the frame.
    score : array_like, shape (N,), optional
        The points with the highest scores of a cell are kept (ties: the earlier); default the
        first ones.
    cell_px : int
        Side of a square cell (pixels). The grid is centred on the frame, so that a picture
        flipped left to right has the mirrored grid.
    per_cell : int
        Points kept per cell.

    Returns
    -------
    ndarray of int, shape (M,)
    """
    p = np.asarray(points, float).reshape(-1, 2)
    if len(p) == 0:
        return np.zeros(0, np.intp)
    # One point per position: SIFT gives a keypoint once per dominant orientation, and a corner
    # may sit on a SIFT match; as two tracks they would count twice as evidence.
    _, first = np.unique(np.round(p / DUPLICATE_PX).astype(np.int64), axis=0, return_index=True)
    idx = np.sort(first)
    p = p[idx]
    h, w = shape[:2]
    # Cells counted from the frame's centre outwards: x and (w - 1 - x) fall in mirrored cells.
    cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
    col = np.floor((p[:, 0] - cx) / cell_px).astype(np.int64)
    row = np.floor((p[:, 1] - cy) / cell_px).astype(np.int64)
    cell = (row + 10_000) * 100_000 + (col + 10_000)
    if score is None:
        rank_in = np.arange(len(p))
    else:
        rank_in = np.argsort(np.argsort(-np.asarray(score, float)[idx], kind="stable"), kind="stable")
    order = np.lexsort((rank_in, cell))
    sorted_cells = cell[order]
    first_of_cell = np.r_[0, np.flatnonzero(np.diff(sorted_cells)) + 1]
    rank = np.arange(len(order)) - np.repeat(first_of_cell, np.diff(np.r_[first_of_cell, len(order)]))
    return idx[np.sort(order[rank < per_cell])]
