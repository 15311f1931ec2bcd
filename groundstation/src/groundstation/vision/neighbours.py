"""The k nearest neighbours of each point that are far enough apart in an earlier frame.

Both the depth (``depth.nearest_neighbours``) and the paper's local pairing
(``regions.SectionRatios``) pair each point of frame 3 with its k nearest points there, skipping
those nearer than a minimum distance in the earlier frame (their ratio is mostly localisation
noise). Done densely, that is an N x N distance matrix per frame and a partial sort of every
row: O(N^2), and 40 % of a view's numerical work after frame 3 with 400 tracks.

:func:`nearest_far_enough` gives exactly the same neighbour set from a k-d tree
(``scipy.spatial.cKDTree``): each point's ``CANDIDATES`` nearest points are its candidates; their
distances are computed with the very expressions of the dense matrices (``np.hypot`` of the
coordinate differences, so bit for bit the same numbers), the far-enough ones sorted, and the
first k kept. A row is only answered this way when that is provably the dense answer: at least
k candidates are far enough, the k-th is strictly nearer than the next one (no tie that the
dense partial sort would break its own way), and strictly nearer, beyond rounding, than the
farthest candidate (so no point outside the candidates can come between). Any other row (a
cluster of close points, very few points) is computed densely, as before. The order of a row's
neighbours is not kept (the callers take medians and counts over the row).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

# Candidates per point: 8 or 10 neighbours are wanted; points within the minimum distance in the
# earlier frame (12 px) are a few at most after the tracks' bucketing (3 per 32 px cell).
CANDIDATES = 32
# Below this many points the dense computation is as fast.
MIN_POINTS_FOR_TREE = 64
# The k-d tree's Euclidean distance and np.hypot differ by rounding only (1e-16 relative).
_ROUNDING = 1e-9


def candidate_query(later, candidates: int = CANDIDATES):
    """Each point's nearest ``candidates`` points of ``later`` (itself included): the distances
    to the farthest of them (k-d tree), their indices, and their exact distances (np.hypot).
    A query can serve several earlier frames with the same later points (see
    :func:`nearest_far_enough`)."""
    b = np.asarray(later, np.float64)
    m = min(candidates + 1, len(b))
    reach, idx = cKDTree(b).query(b, m)
    d_b = np.hypot(b[:, None, 0] - b[idx, 0], b[:, None, 1] - b[idx, 1])
    return reach[:, -1], idx, d_b


def nearest_far_enough(later, earlier, k: int, min_distance: float, dense, *,
                       candidates: int = CANDIDATES, query=None) -> np.ndarray:
    """The ``k`` nearest points of each point in ``later`` among those at least ``min_distance``
    away in ``earlier``: the set the caller's dense computation gives.

    Parameters
    ----------
    later, earlier : ndarray, shape (N, 2), float64
        The same points in the later frame (where nearness is measured) and the earlier one
        (where they must be ``min_distance`` apart); finite.
    k : int
        Neighbours per point, 1 <= k <= N - 1.
    min_distance : float
        Pixels.
    dense : callable
        ``dense(rows)``: the caller's dense computation of those rows (an index array; None: all
        rows), (len(rows), k) indices with -1 for a missing neighbour. Used for few points and
        for every row the candidates cannot answer exactly.
    candidates : int
        Nearest points examined per point.
    query : tuple, optional
        :func:`candidate_query` of ``later`` with these ``candidates``, when already made.

    Returns
    -------
    ndarray of int, shape (N, k)
        Indices of each row's neighbours, in no particular order; -1 for a missing one.
    """
    b = np.asarray(later, np.float64)
    a = np.asarray(earlier, np.float64)
    n = len(b)
    m = min(candidates + 1, n)
    if n < MIN_POINTS_FOR_TREE or m <= k + 1:
        return dense(None)
    # The same expressions as the dense matrices, elementwise: the same numbers.
    reach, idx, d_b = candidate_query(b, candidates) if query is None else query
    d_a = np.hypot(a[:, None, 0] - a[idx, 0], a[:, None, 1] - a[idx, 1])
    d_b = np.where(d_a < max(min_distance, 1e-9), np.inf, d_b)
    order = np.argsort(d_b, axis=1, kind="stable")
    ranked = np.take_along_axis(d_b, order, axis=1)
    kth = ranked[:, k - 1]
    exact = np.isfinite(kth) & (ranked[:, k] > kth)
    if m < n:
        exact &= kth < reach * (1.0 - _ROUNDING)
    out = np.take_along_axis(idx, order[:, :k], axis=1).astype(np.intp)
    redo = np.flatnonzero(~exact)
    if len(redo):
        out[redo] = dense(redo)
    return out
