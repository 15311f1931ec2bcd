"""Metric depth of every tracked point from the expansion cues, anchored on the LIDAR.

A surface at depth Z (frame 3) seen from a step s farther away (frame 1 or 2) looks
``Z_earlier / Z = (Z + s) / Z`` times larger, so the distance ratio dR of a pair on it gives
``Z = s / (dR - 1)``: the inverse depth ``rho = (dR - 1) / s`` is linear in the measured ratio,
and the noise is Gaussian in rho, not in Z. Each point gets three estimates of rho:

* the median distance ratio to its k nearest neighbours, frames 1 -> 3 (s = 30 cm),
* the same frames 2 -> 3 (s = 15 cm),
* its keypoint scale change 1 -> 3 (noisy, weighted accordingly),

combined by inverse variance. A point whose 15 and 30 cm estimates disagree beyond their
uncertainty, or that contracts, or that would be nearer than 20 cm, is an outlier (a wrong match);
so is a point whose own displacement does not fit its depth (:func:`motion_residuals`: a
T-junction at a silhouette, whose neighbours lie at other depths).
The neighbour ratios are invariant to the drone's small yaw, pitch and roll between frames (a
shift and an in-plane rotation of the picture), which a per-point radial cue is not.

The LIDAR anchors the scale: the points around the image centre, where its beam hits the frontal
obstacle, must be at its reading. When their median disagrees with it beyond their uncertainty
(e.g. a frame captured late, so the true step was not the nominal one) every depth is rescaled.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..checks import check_points, check_range
from .neighbours import nearest_far_enough

NEIGHBOURS = 8
MIN_PAIR_DISTANCE_PX = 12.0
# Keypoint localisation noise (pixels, one coordinate) in the floor of a ratio's uncertainty.
LOCALISATION_PX = 0.5
# SIFT's size estimate varies by several percent between frames: sigma of a scale ratio.
SCALE_RATIO_SIGMA = 0.08
MIN_DEPTH_M = 0.2
OUTLIER_SIGMAS = 3.0
MAX_RANGE_M = 20.0
# Horizontal neighbours: a vertical offset counts this many times in the neighbour search.
ROW_WEIGHT = 3.0
# The anchor: points within this tangent of the optical axis are on the LIDAR's obstacle.
ANCHOR_TANGENT = 0.06
ANCHOR_MIN_POINTS = 3
ANCHOR_SCALE_LIMITS = (0.7, 1.4)
# Own motion: a point whose displacement 1 -> 3 misses what its depth predicts by more than this many
# robust sigmas of all the residuals, and by at least MOTION_MIN_PX, is rejected (see motion_residuals).
MOTION_SIGMAS = 6.0
MOTION_MIN_PX = 3.0
MOTION_MIN_POINTS = 12


@dataclasses.dataclass
class DepthEstimate:
    """Depth of each tracked point at frame 3.

    Attributes
    ----------
    inverse_depth : ndarray, shape (N,)
        rho (1/m); may be <= 0 for very far points.
    sigma : ndarray, shape (N,)
        Its standard deviation (1/m).
    inlier : ndarray of bool, shape (N,)
        False for the rejected (inconsistent) points.
    anchor : dict
        The LIDAR check: reading, measured depth, scale applied, points used.
    """

    inverse_depth: np.ndarray
    sigma: np.ndarray
    inlier: np.ndarray
    anchor: dict

    @property
    def depth_m(self) -> np.ndarray:
        """Depth (m) at frame 3, capped at MAX_RANGE_M; NaN for outliers."""
        rho = np.maximum(self.inverse_depth, 1.0 / MAX_RANGE_M)
        return np.where(self.inlier, 1.0 / rho, np.nan)

    @property
    def depth_sigma_m(self) -> np.ndarray:
        """Standard deviation of the depth (m), by propagation sigma_Z = sigma_rho / rho^2, capped."""
        rho = np.maximum(self.inverse_depth, 1.0 / MAX_RANGE_M)
        return np.where(self.inlier, np.minimum(self.sigma / rho ** 2, MAX_RANGE_M), np.nan)


def nearest_neighbours(later, earliest=None, *, k: int = NEIGHBOURS, min_distance: float = MIN_PAIR_DISTANCE_PX,
                       horizontal: bool = False):
    """The ``k`` nearest neighbours of each point in the later frame (N, k), -1 where missing.

    Neighbours nearer than ``min_distance`` pixels in ``earliest`` (the earliest frame, where
    distances are smallest) are skipped: their ratio would be mostly localisation noise. With
    ``horizontal`` the neighbours are sought along the rows (vertical offsets count
    :data:`ROW_WEIGHT` times) and only the horizontal offset must reach ``min_distance``.
    """
    b = check_points(later, "later")
    check_range(k, "k", 1, 1000)
    n = len(b)
    kk = min(k, n - 1)
    if kk < 1:
        return np.full((n, 0), -1, np.intp)
    wy = ROW_WEIGHT if horizontal else 1.0

    def dense(rows):
        r = slice(None) if rows is None else rows
        d_b = np.hypot(np.subtract.outer(b[r, 0], b[:, 0]), wy * np.subtract.outer(b[r, 1], b[:, 1]))
        if earliest is not None:
            d_a = np.abs(np.subtract.outer(a[r, 0], a[:, 0])) if horizontal else \
                np.hypot(np.subtract.outer(a[r, 0], a[:, 0]), np.subtract.outer(a[r, 1], a[:, 1]))
            d_b[d_a < max(min_distance, 1e-9)] = np.inf
        else:
            d_b[d_b < max(min_distance, 1e-9)] = np.inf
        nearest = np.argpartition(d_b, kk - 1, axis=1)[:, :kk] if kk < n - 1 else np.argsort(d_b, axis=1)[:, :kk]
        missing = ~np.isfinite(np.take_along_axis(d_b, nearest, axis=1))
        return np.where(missing, -1, nearest)

    if earliest is None:
        return dense(None)
    a = check_points(earliest, "earliest")
    if horizontal:
        return dense(None)
    # The same neighbour sets from a k-d tree, without the N x N matrices (see ``neighbours``).
    return nearest_far_enough(b, a, kk, min_distance, dense)


def neighbour_expansion(earlier, later, *, k: int = NEIGHBOURS, min_distance: float = MIN_PAIR_DISTANCE_PX,
                        neighbours=None, horizontal: bool = False):
    """Median distance ratio of each point to its ``k`` nearest neighbours, with its uncertainty.

    Parameters
    ----------
    earlier, later : array_like, shape (N, 2)
        Positions (pixels, undistorted) of the same points in two frames.
    k : int
        Neighbours per point (nearest in the later frame, among those at least ``min_distance``
        away in the earlier one).
    min_distance : float
        Pixels; nearer pairs are too noisy.
    neighbours : ndarray of int, shape (N, k), optional
        Precomputed :func:`nearest_neighbours` (-1 = none).
    horizontal : bool
        Ratios of the horizontal offsets only (see :func:`estimate_depths`).

    Returns
    -------
    ratio, sigma : ndarray, shape (N,)
        NaN where a point has no usable neighbour.
    """
    a = check_points(earlier, "earlier")
    b = check_points(later, "later")
    if a.shape != b.shape:
        raise ValueError(f"later: shape {b.shape} differs from earlier {a.shape}")
    n = len(a)
    if neighbours is None:
        neighbours = nearest_neighbours(b, a, k=k, min_distance=min_distance, horizontal=horizontal)
    if n < 2 or neighbours.shape[1] == 0:
        return np.full(n, np.nan), np.full(n, np.nan)
    ok = neighbours >= 0
    nb = np.where(ok, neighbours, 0)
    if horizontal:
        da = np.abs(a[nb, 0] - a[:, :1])
        db = np.abs(b[nb, 0] - b[:, :1])
    else:
        da = np.hypot(a[nb, 0] - a[:, :1], a[nb, 1] - a[:, 1:])
        db = np.hypot(b[nb, 0] - b[:, :1], b[nb, 1] - b[:, 1:])
    ok &= da >= 1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        r = db / np.where(ok, da, 1.0)
    count = ok.sum(1)
    ratio = _row_median(r, ok, count)
    mad = _row_median(np.abs(r - ratio[:, None]), ok, count)
    typical = _row_median(da, ok, count)
    # The spread of the neighbours' ratios, but never below what the localisation noise of two
    # points allows on the typical pair distance; the median of m values has ~1.25 / sqrt(m) of
    # one value's sigma.
    floor = np.sqrt(2.0) * LOCALISATION_PX * np.sqrt(2.0) / np.maximum(typical, 1e-9)
    spread = np.maximum(1.4826 * mad, floor)
    sigma = 1.25 * spread / np.sqrt(np.maximum(count, 1))
    ratio[count == 0] = np.nan
    sigma[count == 0] = np.nan
    return ratio, sigma


def _row_median(values, valid, count):
    """Median of each row over its ``valid`` entries (NaN for a row without any): np.nanmedian's
    result without its masked-array overhead (a tenth of the time on 300 x 8)."""
    v = np.sort(np.where(valid, values, np.inf), axis=1)
    rows = np.arange(len(v))
    lo = v[rows, np.maximum(count - 1, 0) // 2]
    hi = v[rows, np.maximum(count, 1) // 2 - (count == 0)]
    with np.errstate(invalid="ignore"):
        out = 0.5 * (lo + hi)
    out[count == 0] = np.nan
    return out


def inverse_depth_from_ratio(ratio, step_m):
    """rho = (dR - 1) / s (1/m): the inverse depth at the later frame of a surface whose pairs
    expanded by ``ratio`` over a step of ``step_m`` metres towards it."""
    check_range(step_m, "step_m", 1e-4, 100.0)
    return (np.asarray(ratio, float) - 1.0) / step_m


def depth_from_ratio(ratio, step_m):
    """Z = s / (dR - 1) (m) at the later frame; inf for dR <= 1."""
    rho = inverse_depth_from_ratio(ratio, step_m)
    with np.errstate(divide="ignore"):
        return np.where(rho > 0, 1.0 / np.where(rho > 0, rho, 1.0), np.inf)


def _unroll(reference, points):
    """``points`` rotated about their centroid by the roll (in-image rotation) that a similarity
    fitted to ``reference`` -> ``points`` finds, so that rows stay rows."""
    import cv2

    if len(points) < 3:
        return points
    m, _ = cv2.estimateAffinePartial2D(np.float32(reference), np.float32(points), method=cv2.LMEDS)
    if m is None:
        return points
    angle = np.arctan2(m[1, 0], m[0, 0])
    c, s = np.cos(-angle), np.sin(-angle)
    centre = points.mean(0)
    q = points - centre
    return np.c_[c * q[:, 0] - s * q[:, 1], s * q[:, 0] + c * q[:, 1]] + centre


def motion_residuals(p1, p3, rho, step_m: float, valid=None, *, horizontal: bool = False):
    """How far each point's own displacement, frame 1 -> 3, misses what its depth predicts.

    Flying ``step_m`` straight towards a scene, a point at inverse depth ``rho`` (at frame 3)
    moves away from the focus of expansion ``e`` by ``p3 - p1 = k (p3 - e)`` with
    ``k = s rho / (1 + s rho)``; the drone's small rotations add a shift, which a rolling
    shutter makes vary along the rows. The focus and the rotation's first-order flow (shift, roll,
    skew along the rows, and the quadratic terms of yaw and pitch) are fitted to all valid points
    by iteratively reweighted least squares.

    The neighbour ratios give a point the depth of the pairs it forms. A point that does not move
    with any one surface, a T-junction where a near silhouette crosses a far edge, or a corner
    of a box's bottom against the floor, forms pairs across depths: near the frame's edges, far
    from the focus, their ratios are wildly wrong with a small spread (a red box's foot at 3.9 m
    read 1.4 m +- 0.04 and blocked a free side), while its own motion, large there, shows its
    depth does not fit it.

    Parameters
    ----------
    p1, p3 : array_like, shape (N, 2)
        Undistorted positions (pixels) in frames 1 and 3.
    rho : array_like, shape (N,)
        Inverse depth (1/m) at frame 3 from the ratios measured over ``step_m``.
    step_m : float
        Distance between frames 1 and 3 the ratios were converted with (m).
    valid : array_like of bool, shape (N,), optional
        Points to fit and judge (default: finite ``rho``).
    horizontal : bool
        Horizontal displacements only (a rolling shutter's pitch stretches the vertical ones).

    Returns
    -------
    residual : ndarray, shape (N,)
        Pixels; NaN where not judged.
    scale : float
        Robust sigma of the residuals (pixels); NaN with fewer than :data:`MOTION_MIN_POINTS`.
    """
    a = check_points(p1, "p1")
    b = check_points(p3, "p3")
    r = np.asarray(rho, float)
    check_range(step_m, "step_m", 1e-4, 100.0)
    ok = np.isfinite(r) if valid is None else (np.asarray(valid, bool) & np.isfinite(r))
    residual = np.full(len(b), np.nan)
    if ok.sum() < MOTION_MIN_POINTS:
        return residual, float("nan")
    sr = np.maximum(step_m * r[ok], 0.0)  # a contracting point within its noise is far: k = 0
    k = sr / (1.0 + sr)
    q, disp = b[ok], b[ok] - a[ok]
    m = len(q)
    # Unknowns: the focus (ex, ey), then the rotation's first-order flow about the view's centre
    # (x, y in hundreds of pixels): a shift (a0, b0), roll and a rolling shutter's skew (a1 y,
    # b1 y, b2 x) and the perspective terms of yaw and pitch (c1 x^2 + c2 x y, c1 x y + c2 y^2).
    centre = 0.5 * (b[ok].min(0) + b[ok].max(0))
    x, y = ((q - centre) / 100.0).T
    one, zero = np.ones(m), np.zeros(m)
    rows_x = np.c_[-k, zero, one, y, zero, zero, zero, x * x, x * y]
    rows_y = np.c_[zero, -k, zero, zero, one, y, x, x * y, y * y]
    rhs_x, rhs_y = disp[:, 0] - k * q[:, 0], disp[:, 1] - k * q[:, 1]
    if horizontal:
        design, rhs = rows_x[:, [0, 2, 3, 7, 8]], rhs_x
    else:
        design, rhs = np.vstack([rows_x, rows_y]), np.concatenate([rhs_x, rhs_y])
    weight = np.ones(m)
    scale = 1.0
    for _ in range(6):
        wr = weight if horizontal else np.concatenate([weight, weight])
        # The normal equations (9 x 9, coordinates in hundreds of pixels), solved by least squares so
        # that a singular system (every point at one depth: focus and shift alike) takes the
        # minimum-norm solution: a tenth of the time of lstsq on the 2 x 1500 rows.
        wd = design * (wr * wr)[:, None]
        sol, *_ = np.linalg.lstsq(design.T @ wd, wd.T @ rhs, rcond=1e-12)
        res = rhs - design @ sol
        res = np.abs(res) if horizontal else np.hypot(res[:m], res[m:])
        scale = max(1.4826 * float(np.median(res)), 0.1)
        weight = 1.0 / np.maximum(1.0, res / (2.0 * scale))  # Huber
    residual[ok] = res
    return residual, scale


def estimate_depths(p1, p2, p3, *, step13_m: float, step23_m: float, sizes1=None, sizes3=None,
                    k: int = NEIGHBOURS, lidar_m: float | None = None, tangents=None,
                    horizontal: bool = False) -> DepthEstimate:
    """Depth at frame 3 of every track, fused from the 30 cm, 15 cm and scale cues.

    Parameters
    ----------
    p1, p2, p3 : array_like, shape (N, 2)
        Undistorted positions (pixels) of the tracks in frames 1, 2 and 3.
    step13_m, step23_m : float
        Distances flown between frames 1 and 3, 2 and 3 (m; the LIDAR's differences).
    sizes1, sizes3 : array_like, shape (N,), optional
        Keypoint sizes in frames 1 and 3 (the scale-change cue).
    k : int
        Neighbours of each point.
    lidar_m : float, optional
        LIDAR reading at frame 3 (m): the scale anchor and check.
    tangents : ndarray, shape (N, 2), optional
        Horizontal and vertical tangents of the frame-3 points (see ``CameraModel.tangents``),
        to find the points on the LIDAR's beam.
    horizontal : bool
        Ratios of horizontal offsets between neighbours along the rows, after the frames' roll
        is taken out: a rolling shutter reads the rows one after another, so pitching during the
        readout stretches vertical distances differently in each frame, while the points of one
        row are read together. Default False (full distances, as the paper): on the rig's
        degraded frames both gave the same decisions (21/22 safe, 17/18 preferred, one trial).

    Returns
    -------
    DepthEstimate
    """
    p1, p2, p3 = (check_points(p, name) for p, name in ((p1, "p1"), (p2, "p2"), (p3, "p3")))
    if not p1.shape == p2.shape == p3.shape:
        raise ValueError(f"p2, p3: shapes {p2.shape}, {p3.shape} differ from p1 {p1.shape}")
    n = len(p3)
    # The same neighbours for both separations (nearest in frame 3, far enough apart in frame 1).
    if horizontal:
        p2, p3 = _unroll(p1, p2), _unroll(p1, p3)
    neighbours = nearest_neighbours(p3, p1, k=k, horizontal=horizontal)
    r13, s13 = neighbour_expansion(p1, p3, neighbours=neighbours, horizontal=horizontal)
    r23, s23 = neighbour_expansion(p2, p3, neighbours=neighbours, horizontal=horizontal)
    rho13, sig13 = inverse_depth_from_ratio(r13, step13_m), s13 / step13_m
    rho23, sig23 = inverse_depth_from_ratio(r23, step23_m), s23 / step23_m
    estimates = [(rho13, sig13), (rho23, sig23)]
    if sizes1 is not None and sizes3 is not None:
        sr = np.asarray(sizes3, float) / np.maximum(np.asarray(sizes1, float), 1e-9)
        estimates.append((inverse_depth_from_ratio(sr, step13_m), np.full(n, SCALE_RATIO_SIGMA / step13_m)))
    num = np.zeros(n)
    den = np.zeros(n)
    for rho, sig in estimates:
        ok = np.isfinite(rho) & np.isfinite(sig) & (sig > 0)
        w = np.where(ok, 1.0 / np.where(ok, sig, 1.0) ** 2, 0.0)
        num += w * np.where(ok, rho, 0.0)
        den += w
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)
        sigma = np.where(den > 0, 1.0 / np.sqrt(np.where(den > 0, den, 1.0)), np.nan)
    inlier = np.isfinite(rho)
    both = np.isfinite(rho13) & np.isfinite(rho23)
    disagree = both & (np.abs(rho13 - rho23) > OUTLIER_SIGMAS * np.hypot(sig13, sig23))
    inlier &= ~disagree
    inlier &= rho > -OUTLIER_SIGMAS * np.where(np.isfinite(sigma), sigma, 0.0)  # contracting: a wrong match
    inlier &= rho < 1.0 / MIN_DEPTH_M
    # A point whose own motion misses its depth (motion_residuals): before the anchor, while rho
    # is still the ratios' own over step13_m.
    residual, scale = motion_residuals(p1, p3, rho, step13_m, inlier, horizontal=horizontal)
    astray = np.isfinite(residual) & (residual > max(MOTION_SIGMAS * scale, MOTION_MIN_PX))
    inlier &= ~astray
    anchor = {"lidar_m": lidar_m, "points": 0, "measured_m": None, "scale": 1.0, "applied": False,
              "motion_rejected": int(astray.sum())}
    if lidar_m is not None and tangents is not None and n:
        t = np.asarray(tangents, float)
        on_beam = inlier & (np.abs(t[:, 0]) <= ANCHOR_TANGENT) & (np.abs(t[:, 1]) <= ANCHOR_TANGENT)
        anchor["points"] = int(on_beam.sum())
        if on_beam.sum() >= ANCHOR_MIN_POINTS:
            rho_c = float(np.median(rho[on_beam]))
            sig_c = 1.25 * float(np.sqrt(np.mean(sigma[on_beam] ** 2))) / np.sqrt(on_beam.sum())
            if rho_c > 0:
                anchor["measured_m"] = 1.0 / rho_c
                scale = (1.0 / lidar_m) / rho_c
                # Rescale only when the disagreement is real (beyond 2 sigma) and plausible.
                if abs(1.0 / lidar_m - rho_c) > 2.0 * sig_c and \
                        ANCHOR_SCALE_LIMITS[0] <= scale <= ANCHOR_SCALE_LIMITS[1]:
                    rho = rho * scale
                    sigma = sigma * scale
                    anchor["scale"] = scale
                    anchor["applied"] = True
    return DepthEstimate(rho, sigma, inlier, anchor)
