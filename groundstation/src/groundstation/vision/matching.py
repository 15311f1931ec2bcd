"""Matching keypoints between frames, chained 1 -> 2 -> 3 as in the paper (section 3.2, Figure 4).

Each link keeps a match only when it passes, in order:

1. Lowe's ratio test (best descriptor distance < ``ratio`` x second best),
2. the cross-check (the two keypoints are each other's best match),
3. a search window, applied before the ratio test: around the position predicted by the
   frame-to-frame similarity fitted to the unambiguous matches, elongated along the ray from the
   image centre (depth only moves a point along it); 20% of the frame width when no fit exists,
4. geometric consistency: inlier of a RANSAC fundamental matrix between the two frames,
5. the scale-change cue (Table 2): the later keypoint must not be smaller than the earlier one.

Why a fundamental matrix and not a homography or a "scale about the focus of expansion" fit:
the depth cue we are after is precisely that points at different depths expand differently, so
any model with one expansion factor (a homography, a similarity about a point) rejects the points
that carry the information (the near obstacle, or the far free region). The epipolar constraint
holds for every static point whatever its depth, and it tolerates the small yaw/pitch the drone
makes between frames; it only rejects matches inconsistent with a rigid camera motion.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from .features import Features

RATIO = 0.8
MAX_DISPLACEMENT_FRACTION = 0.2  # of the frame width
RANSAC_THRESHOLD_PX = 1.5
# The paper rejects a match whose scale ratio is below 1 (Table 2). Points of the far free
# region barely change scale (ratio 1.02 for a wall at 8 m and 30 cm), and SIFT's size
# estimate varies by ~10% between frames, so the strict rule would throw away about half the
# free-region evidence. 0.85 keeps those and still rejects the clearly shrinking (wrong) ones.
MIN_SCALE_RATIO = 0.85
# The motion prior of match_descriptors (see _prior_window). PRIOR_RATIO: the stricter ratio test
# of the matches the similarity is fitted to. Radial reach: a 15 cm step at >= 1.2 m expands a
# point by 1.0 to 1.125 while the fitted mean is ~1.05, so depth moves it by at most ~0.08 r
# radially; 0.1 r + 10 px leaves room for the noise. Across the ray only noise and the
# similarity's misfit remain (a yaw is not exactly a shift at the frame's edges): 10 px.
PRIOR_RATIO = 0.7
MIN_PRIOR_MATCHES = 8
PRIOR_FIT_PX = 4.0
PRIOR_RADIAL_PX = 10.0
PRIOR_RADIAL_SLOPE = 0.14
PRIOR_TANGENTIAL_PX = 10.0


def match_descriptors(a: Features, b: Features, *, rows=None, ratio: float = RATIO,
                      cross_check: bool = True, max_displacement=None, motion_prior: bool = False):
    """Match keypoints of frame ``a`` to frame ``b``.

    Parameters
    ----------
    a, b : Features
        Keypoints of the earlier and the later frame (same detector).
    rows : ndarray of int, shape (M,), optional
        Only these keypoints of ``a`` are matched (the frame-2 points already matched to frame 1,
        as the paper chains them). Default: all.
    ratio : float
        Lowe's ratio test threshold, in (0, 1]: best distance < ratio x second best among the
        candidates of the window.
    cross_check : bool
        Keep a match only if the ``a`` point is also the best match of the ``b`` point among
        the queried ``a`` points (a mutual best match).
    max_displacement : float, optional
        Radius (pixels) of the window around the point's position in ``a``; ``inf`` for no
        window. Default: 20% of the frame width.
    motion_prior : bool
        First fit the frame-to-frame similarity (rotation, shift, mean expansion) to the
        unambiguous matches, then search each point in a narrow window around its predicted
        position, elongated along the ray from the image centre, the only direction in which
        depth moves a point (see :func:`_prior_window`). Falls back to the plain window when
        fewer than :data:`MIN_PRIOR_MATCHES` unambiguous matches exist.

    Returns
    -------
    ia, ib : ndarray of int, shape (K,)
        Indices into ``a`` and ``b`` of the matched keypoints.
    """
    if not 0 < ratio <= 1:
        raise ValueError(f"ratio: {ratio!r} is outside (0, 1]")
    rows = np.arange(len(a)) if rows is None else np.asarray(rows, dtype=np.intp)
    if len(rows) == 0 or len(b) == 0:
        return np.zeros(0, np.intp), np.zeros(0, np.intp)
    if max_displacement is None:
        max_displacement = MAX_DISPLACEMENT_FRACTION * a.shape[1]
    dist = _distances(a.descriptors[rows], b.descriptors)  # (M, len(b)); squared for L2
    outside = None
    if motion_prior:
        outside = _prior_window(a, b, rows, dist, ratio)
    if outside is None and np.isfinite(max_displacement):
        # The window comes before the ratio test: on repetitive textures (bricks, tiles, a
        # pattern printed twice on a box) a look-alike far away is not an ambiguity, since the
        # point cannot have moved there in 15 cm.
        p = a.points[rows]
        far = np.subtract.outer(p[:, 0], b.points[:, 0]) ** 2 + np.subtract.outer(p[:, 1], b.points[:, 1]) ** 2
        outside = far > float(max_displacement) ** 2
    if outside is not None:
        dist = np.where(outside, np.inf, dist)
    return _select(dist, rows, ratio, cross_check, a.binary)


def _select(dist, rows, ratio, cross_check, binary):
    """Ratio test and cross-check on a (possibly windowed) distance matrix."""
    if dist.shape[1] >= 2:
        # argmin, then the minimum of the rest: the same two values as a partition at 1 (a row
        # whose two smallest tie fails the ratio test whichever index is "best"), at a sixth of
        # argpartition's cost per row.
        every = np.arange(len(dist))
        best = np.argmin(dist, axis=1)
        rest = dist.copy()
        rest[every, best] = np.inf
        two = np.c_[dist[every, best], rest.min(axis=1)]
    else:
        best = np.zeros(len(rows), np.intp)
        two = np.c_[dist[:, 0], np.full(len(dist), np.inf)]
    limit = ratio if binary else ratio ** 2  # L2 distances are squared
    ok = np.isfinite(two[:, 0]) & (two[:, 0] < limit * two[:, 1])
    if cross_check:
        back = np.argmin(dist, axis=0)
        ok &= back[best] == np.arange(len(rows))
    return rows[ok], best[ok]


def _prior_window(a: Features, b: Features, rows, dist, ratio):
    """Mask (M, len(b)) of candidates outside each point's predicted window, or None.

    Between two frames of the approach a static point moves by the camera's small rotation
    (about a shift and a roll in the image), the mean expansion, and its own depth's deviation
    from that mean, which is radial from the focus of expansion (the image centre, the flight
    being along the optical axis to within a few degrees). The first three are a similarity
    fitted (RANSAC) to the matches that pass the ratio test against the whole frame; the last one
    is bounded by a window elongated along the ray: +-(PRIOR_RADIAL_PX + PRIOR_RADIAL_SLOPE * r)
    radially, +-PRIOR_TANGENTIAL_PX across. On the hangar's brick walls the 20% window holds
    several identical bricks and the ratio test rejects them all; this window holds one.
    """
    sure_a, sure_b = _select(dist, rows, PRIOR_RATIO * ratio / RATIO, True, a.binary)
    if len(sure_a) < MIN_PRIOR_MATCHES:
        return None
    m, inliers = cv2.estimateAffinePartial2D(a.points[sure_a], b.points[sure_b], method=cv2.RANSAC,
                                             ransacReprojThreshold=PRIOR_FIT_PX, maxIters=500,
                                             confidence=0.99)
    if m is None or inliers is None or inliers.sum() < MIN_PRIOR_MATCHES:
        return None
    pred = (a.points[rows].astype(np.float64) @ m[:, :2].T + m[:, 2]).astype(np.float32)
    h, w = a.shape
    ray = pred - np.float32([(w - 1) / 2.0, (h - 1) / 2.0])
    r = np.hypot(ray[:, 0], ray[:, 1])
    u = ray / np.maximum(r, np.float32(1e-6))[:, None]
    reach = PRIOR_RADIAL_PX + PRIOR_RADIAL_SLOPE * r
    # Scaled unit vectors: (d . u) / reach and (d x u) / PRIOR_TANGENTIAL_PX in two products each.
    ur, ut = u / reach[:, None], u / np.float32(PRIOR_TANGENTIAL_PX)
    dx = np.subtract.outer(pred[:, 0], b.points[:, 0])
    dy = np.subtract.outer(pred[:, 1], b.points[:, 1])
    radial = dx * ur[:, :1] + dy * ur[:, 1:]
    across = dx * ut[:, 1:] - dy * ut[:, :1]
    radial *= radial
    across *= across
    radial += across
    return radial > 1.0


def _distances(da: np.ndarray, db: np.ndarray) -> np.ndarray:
    """Full distance matrix (len(da), len(db)): squared L2, or Hamming for binary descriptors."""
    if da.dtype == np.uint8:
        out = np.zeros((len(da), len(db)), np.float32)
        for k in range(da.shape[1]):
            out += np.bitwise_count(np.bitwise_xor.outer(da[:, k], db[:, k]))
        return out
    da = da.astype(np.float32, copy=False)
    db = db.astype(np.float32, copy=False)
    d = (np.einsum("ij,ij->i", da, da)[:, None] + np.einsum("ij,ij->i", db, db)[None, :]
         - 2.0 * (da @ db.T))
    np.maximum(d, 0.0, out=d)
    return d


def geometric_inliers(pa: np.ndarray, pb: np.ndarray, *, threshold: float = RANSAC_THRESHOLD_PX,
                      seed: int = 0) -> np.ndarray:
    """Inliers of a RANSAC fundamental matrix between matched points.

    Parameters
    ----------
    pa, pb : ndarray, shape (K, 2)
        Matched positions (pixels) in the earlier and the later frame.
    threshold : float
        Maximum distance (pixels) from the epipolar line.
    seed : int
        Seed of OpenCV's RNG, so a decision is reproducible.

    Returns
    -------
    ndarray of bool, shape (K,)
        All True when there are fewer than 8 matches (too few to test: the other checks remain).
    """
    n = len(pa)
    if n < 8:
        return np.ones(n, bool)
    cv2.setRNGSeed(seed)
    f, mask = cv2.findFundamentalMat(np.float32(pa), np.float32(pb), cv2.FM_RANSAC,
                                     threshold, 0.999)
    if f is None or mask is None:
        return np.ones(n, bool)
    return mask.ravel().astype(bool)


def scale_consistent(size_a: np.ndarray, size_b: np.ndarray, *,
                     min_ratio: float = MIN_SCALE_RATIO) -> np.ndarray:
    """The scale-change cue: True where ``size_b / size_a >= min_ratio``.

    Approaching an object makes its keypoints larger (Table 2); a match whose later keypoint is
    clearly smaller is wrong. ``min_ratio=1.0`` is the paper's strict rule.

    Parameters
    ----------
    size_a, size_b : ndarray, shape (K,)
        Keypoint sizes (pixels) in the earlier and the later frame.
    """
    return np.asarray(size_b, float) >= min_ratio * np.asarray(size_a, float)


@dataclasses.dataclass
class LinkStats:
    """How many matches survived each check of one link (for the report and the benchmark)."""

    candidates: int = 0
    matched: int = 0
    geometric: int = 0
    scale: int = 0


def match_link(a: Features, b: Features, *, rows=None, ratio: float = RATIO,
               min_scale_ratio: float = MIN_SCALE_RATIO, seed: int = 0, motion_prior: bool = True):
    """One verified link of the chain: descriptors, then geometry, then the scale cue.

    ``rows``, ``ratio`` and ``motion_prior`` are passed to :func:`match_descriptors`.

    Returns
    -------
    ia, ib : ndarray of int, shape (K,)
        Surviving matches.
    stats : LinkStats
    """
    stats = LinkStats(candidates=len(a) if rows is None else len(rows))
    cv2.setRNGSeed(seed)
    ia, ib = match_descriptors(a, b, rows=rows, ratio=ratio, motion_prior=motion_prior)
    stats.matched = len(ia)
    keep = geometric_inliers(a.points[ia], b.points[ib], seed=seed)
    ia, ib = ia[keep], ib[keep]
    stats.geometric = len(ia)
    keep = scale_consistent(a.sizes[ia], b.sizes[ib], min_ratio=min_scale_ratio)
    ia, ib = ia[keep], ib[keep]
    stats.scale = len(ia)
    return ia, ib, stats


def chain(i1: np.ndarray, i2: np.ndarray, j2: np.ndarray, j3: np.ndarray):
    """Chain matches 1->2 (``i1``->``i2``) and 2->3 (``j2``->``j3``) into tracks.

    Returns
    -------
    t1, t2, t3 : ndarray of int, shape (T,)
        Keypoint indices in frames 1, 2 and 3 of each track, ordered by frame-2 index.
    """
    i1, i2 = np.asarray(i1, np.intp), np.asarray(i2, np.intp)
    j2, j3 = np.asarray(j2, np.intp), np.asarray(j3, np.intp)
    if len(np.unique(i2)) == len(i2) and len(np.unique(j2)) == len(j2):
        # The usual case (cross-checked links match each point once): the same tracks as the
        # general form below, without a Python loop over the points.
        found = np.isin(j2, i2)
        t2, t3 = j2[found], j3[found]
        by_i2 = np.argsort(i2, kind="stable")
        t1 = i1[by_i2[np.searchsorted(i2, t2, sorter=by_i2)]]
        order = np.argsort(t2, kind="stable")
        return t1[order], t2[order], t3[order]
    lookup = dict(zip(i2.tolist(), i1.tolist()))
    t2 = np.array([k for k in j2.tolist() if k in lookup], dtype=np.intp)
    pos = {k: n for n, k in enumerate(j2.tolist())}
    t3 = np.array([j3[pos[k]] for k in t2.tolist()], dtype=np.intp)
    t1 = np.array([lookup[k] for k in t2.tolist()], dtype=np.intp)
    order = np.argsort(t2, kind="stable")
    return t1[order], t2[order], t3[order]
