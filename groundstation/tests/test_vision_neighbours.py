"""The k-d tree neighbour search gives exactly the neighbour sets of the dense matrices.

The depth and the paper's local pairing used to find each point's nearest far-enough points
from N x N matrices; ``vision.neighbours`` finds them from a k-d tree. A decision is unchanged
only if every set is the same, ties and clusters included: compared here with the dense
computation written out as it was, on random, clustered and integer-grid points (the grid makes
many exactly equal distances, where a partial sort breaks ties its own way).
"""

import numpy as np
import pytest

from groundstation.vision.depth import estimate_depths, nearest_neighbours
from groundstation.vision.neighbours import MIN_POINTS_FOR_TREE, nearest_far_enough
from groundstation.vision.regions import SectionRatios, _local_ratios, assign_sections


def dense_depth_neighbours(b, a, k, min_distance=12.0):
    """nearest_neighbours before the k-d tree (depth.py at bf5d6a3)."""
    n = len(b)
    kk = min(k, n - 1)
    d_b = np.hypot(np.subtract.outer(b[:, 0], b[:, 0]), np.subtract.outer(b[:, 1], b[:, 1]))
    d_a = np.hypot(np.subtract.outer(a[:, 0], a[:, 0]), np.subtract.outer(a[:, 1], a[:, 1]))
    d_b[d_a < min_distance] = np.inf
    nearest = np.argpartition(d_b, kk - 1, axis=1)[:, :kk] if kk < n - 1 else np.argsort(d_b, axis=1)[:, :kk]
    return np.where(~np.isfinite(np.take_along_axis(d_b, nearest, axis=1)), -1, nearest)


def dense_local_ratios(earlier, later, k, min_distance=12.0):
    """regions._local_ratios before the k-d tree (bf5d6a3)."""
    n = len(earlier)
    out = np.full((n, k), np.nan)
    if n < 2:
        return out
    d_b = np.hypot(np.subtract.outer(later[:, 0], later[:, 0]), np.subtract.outer(later[:, 1], later[:, 1]))
    d_a = np.hypot(np.subtract.outer(earlier[:, 0], earlier[:, 0]), np.subtract.outer(earlier[:, 1], earlier[:, 1]))
    key = np.where(d_a >= min_distance, d_b, np.inf)
    np.fill_diagonal(key, np.inf)
    kk = min(k, n - 1)
    nearest = np.argpartition(key, kk - 1, axis=1)[:, :kk]
    rows = np.arange(n)[:, None]
    valid = np.isfinite(key[rows, nearest])
    out[:, :kk] = np.where(valid, d_b[rows, nearest] / d_a[rows, nearest], np.nan)
    return out


def sets(neighbours):
    return [(frozenset(r[r >= 0].tolist()), int((r < 0).sum())) for r in neighbours]


def values(ratios):
    return [sorted(r[np.isfinite(r)].tolist()) for r in ratios]


def point_sets(seed):
    """Random, clustered and integer-grid points (later frame) and an earlier frame of each."""
    rng = np.random.default_rng(seed)
    for kind in ("random", "clusters", "grid"):
        n = int(rng.integers(MIN_POINTS_FOR_TREE, 450))
        if kind == "random":
            b = rng.random((n, 2)) * [640, 360]
        elif kind == "clusters":
            b = rng.normal(0, 1, (n, 2)) * 25 + rng.integers(0, 4, (n, 1)) * 120
        else:
            b = rng.integers(0, 30, (n, 2)).astype(float) * 8
        noise = 0.0 if kind == "grid" else 0.3
        a = (b - 300.0) * rng.uniform(0.85, 0.97) + 300.0 + rng.normal(0, noise, (n, 2))
        yield kind, b, a


@pytest.mark.parametrize("seed", range(4))
def test_depth_neighbours_are_the_dense_sets(seed):
    for kind, b, a in point_sets(seed):
        assert sets(nearest_neighbours(b, a, k=8)) == sets(dense_depth_neighbours(b, a, 8)), kind


@pytest.mark.parametrize("seed", range(4))
def test_local_pairing_ratios_are_the_dense_ones(seed):
    for kind, b, a in point_sets(seed):
        assert values(_local_ratios(a, b, 10, 12.0)) == values(dense_local_ratios(a, b, 10)), kind


def test_section_ratios_sharing_the_later_frame_are_unchanged():
    # The 15 and 30 cm separations share frame 3's neighbour candidates through one dict.
    rng = np.random.default_rng(11)
    b = rng.random((400, 2)) * [640, 360]
    earlier = [(b - 300) * f + 300 + rng.normal(0, 0.3, b.shape) for f in (0.9, 0.95)]
    sections = assign_sections(b[:, 0], 640)
    shared = {}
    for a in earlier:
        sr = SectionRatios(a, b, sections, pairing="local", later_distances=shared)
        for code, idx in sr.members.items():
            assert values(sr.matrices[code]) == values(dense_local_ratios(a[idx], b[idx], 10)), code


def test_rows_the_tree_cannot_prove_are_computed_densely():
    # Every point of a tight cluster is within the minimum distance of the others in the earlier
    # frame: no candidate is far enough, each row goes to the dense computation.
    rng = np.random.default_rng(3)
    b = np.r_[rng.random((60, 2)) * 5, rng.random((40, 2)) * [640, 360]]
    a = b * 0.95
    calls = []

    def dense(rows):
        calls.append(rows)
        return dense_depth_neighbours(b, a, 8)[slice(None) if rows is None else rows]

    out = nearest_far_enough(b, a, 8, 12.0, dense, candidates=16)
    assert len(calls) == 1 and len(calls[0]) >= 60
    assert sets(out) == sets(dense_depth_neighbours(b, a, 8))


def test_depths_unchanged_on_a_uniform_expansion():
    # A wall 2 m away at frame 3 seen 30 and 15 cm farther: every depth is 2 m, as before.
    rng = np.random.default_rng(0)
    p3 = rng.random((300, 2)) * [600, 340] + [20, 10]
    c = np.array([319.5, 179.5])
    p1 = (p3 - c) * 2.0 / 2.3 + c
    p2 = (p3 - c) * 2.0 / 2.15 + c
    d = estimate_depths(p1, p2, p3, step13_m=0.3, step23_m=0.15)
    assert d.inlier.all()
    assert np.allclose(d.depth_m, 2.0, rtol=1e-6)
