"""The fused decision: the paper's side, vetoed by the free-space evidence (vision.fused)."""

import itertools
import types

import numpy as np
import pytest

from groundstation.vision import Analyzer
from groundstation.vision.freespace import FAR, NEAR, UNKNOWN, FreeSpace
from groundstation.vision.fused import MIN_FREE_SPACE_CONFIDENCE, fuse_decisions
from groundstation.vision.pipeline import far_evidence
from groundstation.vision.safepath import choose_path

MIRROR = {"left": "right", "right": "left", "none": "none"}


def st(left, right):
    return {"left": left, "right": right}


# ----------------------------------------------------------------------------- the rule, branch by branch


def test_paper_side_blocked_and_the_other_free_takes_the_other():
    c = fuse_decisions("left", 0.8, "right", 0.6, st("blocked", "free"))
    assert (c.side, c.source, c.confidence) == ("right", "free-space", 0.6)
    assert "blocked" in c.reason


def test_paper_side_blocked_and_the_other_not_free_hovers():
    for other in ("blocked", "unknown"):
        c = fuse_decisions("right", 0.9, "none", 0.0, st(other, "blocked"))
        assert (c.side, c.source, c.confidence) == ("none", "none", 0.0)
        assert "hover" in c.reason


def test_paper_side_free_keeps_it_and_the_confidences_combine():
    c = fuse_decisions("left", 0.5, "left", 0.6, st("free", "unknown"))
    assert (c.side, c.source) == ("left", "paper")
    assert c.confidence == pytest.approx(1 - 0.5 * 0.4)
    # Free there, but the free-space path preferred the other side: the paper's confidence alone.
    c = fuse_decisions("left", 0.5, "right", 0.6, st("free", "free"))
    assert (c.side, c.source, c.confidence) == ("left", "paper", 0.5)


def test_paper_side_unknown_in_the_map():
    # The other side free in the map: the other side (a texture-less side obstacle shows nothing).
    c = fuse_decisions("right", 0.7, "left", 0.6, st("free", "unknown"))
    assert (c.side, c.source, c.confidence) == ("left", "free-space", 0.6)
    c = fuse_decisions("right", 0.25, "left", 0.9, st("free", "unknown"))
    assert (c.side, c.source, c.confidence) == ("left", "free-space", 0.9)
    # The other blocked: hover. Neither known: the paper's side, its confidence capped.
    c = fuse_decisions("right", 0.7, "none", 0.0, st("blocked", "unknown"))
    assert (c.side, c.source) == ("none", "none") and "hover" in c.reason
    c = fuse_decisions("right", 0.7, "none", 0.0, st("unknown", "unknown"))
    assert (c.side, c.source, c.confidence) == ("right", "paper", 0.5)
    # ... unless the map sees no free space at all on that half of the picture.
    c = fuse_decisions("right", 0.7, "none", 0.0, st("unknown", "unknown"), far_evidence={"left": 9, "right": 0})
    assert c.side == "none" and "hover" in c.reason
    c = fuse_decisions("right", 0.7, "none", 0.0, st("unknown", "unknown"), far_evidence={"left": 0, "right": 4})
    assert c.side == "right"
    # The other blocked by near depth (a side obstacle there) and free evidence on the paper's half:
    # the paper's side, capped; without free evidence there (a box hides the far wall): hover.
    c = fuse_decisions("right", 0.7, "none", 0.0, st("blocked", "unknown"), far_evidence={"left": 0, "right": 4})
    assert (c.side, c.source, c.confidence) == ("right", "paper", 0.5) and "left blocked" in c.reason
    c = fuse_decisions("right", 0.7, "none", 0.0, st("blocked", "unknown"), far_evidence={"left": 5, "right": 0})
    assert c.side == "none" and "hover" in c.reason


def test_paper_none_takes_a_confident_free_space_side():
    c = fuse_decisions("none", 0.0, "left", 0.8, st("free", "blocked"))
    assert (c.side, c.source, c.confidence) == ("left", "free-space", 0.8)
    low = MIN_FREE_SPACE_CONFIDENCE / 2
    c = fuse_decisions("none", 0.0, "left", low, st("free", "unknown"))
    assert (c.side, c.source) == ("none", "none") and "too little confidence" in c.reason
    c = fuse_decisions("none", 0.0, "none", 0.0, st("unknown", "unknown"))
    assert c.side == "none" and "hover" in c.reason


def test_the_rule_is_its_own_mirror_image():
    statuses = ("free", "blocked", "unknown")
    for ps, fs, sl, sr in itertools.product(("left", "right", "none"), ("left", "right", "none"), statuses, statuses):
        status = st(sl, sr)
        if fs != "none" and status[fs] != "free":
            continue
        c = fuse_decisions(ps, 0.6, fs, 0.7, status)
        m = fuse_decisions(MIRROR[ps], 0.6, MIRROR[fs], 0.7, st(sr, sl))
        assert (m.side, m.source, m.confidence) == (MIRROR[c.side], c.source, c.confidence), (ps, fs, sl, sr)


@pytest.mark.parametrize("kwargs, name", [
    ({"paper_side": "up"}, "paper_side"),
    ({"free_side": 3}, "free_side"),
    ({"paper_confidence": 1.5}, "paper_confidence"),
    ({"status": {"left": "free"}}, "status"),
    ({"status": {"left": "maybe", "right": "free"}}, "status"),
    ({"free_side": "left", "status": {"left": "blocked", "right": "free"}}, "status"),
])
def test_bad_arguments_name_the_parameter(kwargs, name):
    args = {"paper_side": "left", "paper_confidence": 0.5, "free_side": "none", "free_confidence": 0.0,
            "status": st("unknown", "unknown"), **kwargs}
    with pytest.raises(ValueError, match=name):
        fuse_decisions(**args)


# ----------------------------------------------------------------------------- blocked in the map


def space(status, nearest, n_far, n_near=None):
    n = len(status)
    edges = np.linspace(0.6, -0.6, n + 1)
    status = np.array(status, np.int8)
    n_near = np.where(status == NEAR, 3, 0) if n_near is None else np.array(n_near)
    return FreeSpace(edges, status, np.array(nearest, float), np.ones(n), n_near, np.array(n_far), 2.2)


def test_a_side_is_blocked_only_by_near_depth_not_by_missing_features():
    # A side box at 1.8 m over the two left bands, the frontal box at 1.2 m in the middle.
    p = choose_path(space([NEAR, NEAR, FAR, NEAR, NEAR, FAR, FAR, FAR], [1.8, 1.8, 6, 1.2, 1.2, 6, 6, 6],
                          [0, 0, 2, 0, 0, 9, 9, 9]), lidar_m=1.2, left_tan=0.6, right_tan=-0.6)
    assert p.sides["left"].blocked and not p.sides["left"].free
    assert not p.sides["right"].blocked and p.sides["right"].free
    # Featureless outer bands: not free, and not blocked either (unknown).
    fs = space([UNKNOWN, FAR, NEAR, NEAR, FAR, UNKNOWN], [np.nan, 6, 1.2, 1.2, 6, np.nan], [0, 5, 0, 0, 5, 0])
    p = choose_path(fs, lidar_m=1.2, left_tan=0.6, right_tan=-0.6)
    assert not p.sides["left"].free and not p.sides["left"].blocked
    assert not p.sides["right"].free and not p.sides["right"].blocked


def test_one_near_point_keeps_a_side_from_free_but_does_not_block_it():
    # The left box of the first case seen by one point in each band (a depth error at the frontal
    # box's silhouette looks alike): no corridor through it, but the side is unknown, not blocked.
    args = ([NEAR, NEAR, FAR, NEAR, NEAR, FAR, FAR, FAR], [1.8, 1.8, 6, 1.2, 1.2, 6, 6, 6], [0, 0, 2, 0, 0, 9, 9, 9])
    p = choose_path(space(*args, n_near=[1, 1, 0, 3, 3, 0, 0, 0]), lidar_m=1.2, left_tan=0.6, right_tan=-0.6)
    assert not p.sides["left"].free and not p.sides["left"].blocked
    p = choose_path(space(*args, n_near=[2, 1, 0, 3, 3, 0, 0, 0]), lidar_m=1.2, left_tan=0.6, right_tan=-0.6)
    assert not p.sides["left"].free and p.sides["left"].blocked


# ----------------------------------------------------------------------------- the analyzer


def test_the_analyzer_defaults_to_the_fused_method_and_keeps_the_others():
    assert Analyzer().method == "fused"
    for m in ("paper", "free-space", "baseline"):
        assert Analyzer(method=m).method == m
    with pytest.raises(ValueError, match="method"):
        Analyzer(method="guess")


def _map(status, free_points, near_points=None):
    n = len(status)
    edges = [0.6 - 1.2 * i / n for i in range(n + 1)]      # left (positive tan) to right
    near_points = [3 if s == "near" else 0 for s in status] if near_points is None else near_points
    return types.SimpleNamespace(details={"free_space": {"edges_tan": edges, "status": status,
                                                         "free_points": free_points, "near_points": near_points}})


def test_far_evidence_counts_only_far_bands_outward_of_a_halfs_near_bands():
    # Left half: far beyond the frontal box's near bands counts; right half: far points in the
    # slit between the frontal box and a side box beside it (near on both sides) do not.
    status = ["far", "far", "near", "near", "near", "near", "far", "near"]
    points = [3, 2, 0, 0, 0, 0, 2, 0]
    assert far_evidence(_map(status, points)) == {"left": 5, "right": 0}
    # Without a near band on a half, every far band of it counts; beyond the outermost near band too.
    assert far_evidence(_map(["far", "unknown", "far", "far", "near", "far", "near", "far"],
                             [1, 0, 2, 4, 0, 3, 0, 6])) == {"left": 7, "right": 6}
    # A near band on one point (a floor point, a depth error at the silhouette) is no obstacle there.
    assert far_evidence(_map(status, points, [1, 0, 5, 5, 5, 5, 0, 1])) == {"left": 5, "right": 2}
    assert far_evidence(_map(["near", "far", "far", "near", "near", "near", "near", "near"],
                             [3, 23, 14, 0, 0, 0, 0, 0], [1, 0, 0, 9, 9, 9, 9, 9]))["left"] == 37
    assert far_evidence(types.SimpleNamespace(details={})) is None
