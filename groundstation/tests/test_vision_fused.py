"""The fused decision: the paper's side, vetoed by the free-space evidence (vision.fused)."""

import itertools
import types

import numpy as np
import pytest

from groundstation.vision import Analyzer
from groundstation.vision.freespace import FAR, NEAR, UNKNOWN, FreeSpace
from groundstation.vision.fused import MIN_FREE_SPACE_CONFIDENCE, choose_probe_side, fuse_decisions
from groundstation.vision.pipeline import edge_far_evidence, far_evidence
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


def test_the_probe_side_is_never_a_side_seen_blocked_and_mirrors():
    statuses = ("free", "blocked", "unknown")
    for sl, sr, el, er, pl in itertools.product(statuses, statuses, (0, 3), (0, 2), ("left", "right", "none")):
        f = {"status": st(sl, sr), "edge_far": {"left": el, "right": er}, "paper_side": pl}
        side, why = choose_probe_side([f], offset_from_line_m=0.05)
        assert side == "none" or f["status"][side] != "blocked", (sl, sr, side)
        mf = {"status": st(sr, sl), "edge_far": {"left": er, "right": el}, "paper_side": MIRROR[pl]}
        assert choose_probe_side([mf], offset_from_line_m=-0.05)[0] == MIRROR[side], (sl, sr, el, er, pl)
        assert why
    assert choose_probe_side([{"status": st("blocked", "blocked")}])[0] == "none"
    with pytest.raises(ValueError, match="fusions"):
        choose_probe_side([])
    with pytest.raises(ValueError, match="fusions"):
        choose_probe_side([{"status": {"left": "free"}}])


def test_edge_far_evidence_counts_the_far_run_that_reaches_the_edge_of_the_view():
    # left half, outward: near (the box), far 2 (a slit), unknown (a side box), far 5 at the edge
    # right half, outward: near, far 3, far 4 at the edge
    edges = [0.6, 0.45, 0.3, 0.15, 0.0, -0.15, -0.3, -0.45, -0.6]
    free = types.SimpleNamespace(details={"free_space": {
        "edges_tan": edges, "status": ["far", "unknown", "far", "near", "near", "far", "far", "far"],
        "free_points": [5, 0, 2, 0, 0, 3, 4, 1], "near_points": [0, 0, 0, 6, 7, 0, 0, 0]}})
    assert edge_far_evidence(free) == {"left": 5, "right": 8}
    free.details["free_space"]["status"][0] = "unknown"      # the side box reaches the edge: no way seen round it
    assert edge_far_evidence(free)["left"] == 0
    assert edge_far_evidence(types.SimpleNamespace(details={})) is None


def test_a_side_obstacle_is_one_beyond_a_slit_of_free_space_not_the_frontal_one_going_on():
    from groundstation.vision.pipeline import side_obstacles
    # campaign flight side-3-right-d0 t01: the frontal box fills the left half to the frame's edge;
    # on the right the far wall shows through the slit between it and the side box, which reaches the edge
    edges = [0.6, 0.45, 0.3, 0.15, 0.0, -0.15, -0.3, -0.45, -0.6]
    fs = {"edges_tan": edges, "status": ["near", "near", "near", "near", "near", "far", "near", "near"],
          "nearest_m": [1.1, 1.1, 1.1, 1.2, 1.2, 3.9, 0.7, 1.1],
          "free_points": [0, 0, 0, 0, 0, 6, 0, 0], "near_points": [9, 14, 17, 12, 3, 0, 6, 28]}
    free = types.SimpleNamespace(details={"free_space": fs})
    assert side_obstacles(free) == {"left": False, "right": True}
    fusion = {"status": st("blocked", "blocked"), "side_obstacle": side_obstacles(free)}
    assert choose_probe_side([fusion])[0] == "left"
    fs["free_points"][5] = 2                                                     # too little to be a slit
    assert side_obstacles(free)["right"] is False
    # side-1-left-d60: a box 0.6 m behind the frontal one, next to it in the picture: deeper than the LIDAR
    free.details["lidar_m"] = [1.5, 1.35, 1.2]
    fs["nearest_m"][0] = 1.8
    assert side_obstacles(free) == {"left": True, "right": False}
    fs["nearest_m"][0] = 1.45                                                    # within the depth's noise
    assert side_obstacles(free)["left"] is False
    assert side_obstacles(types.SimpleNamespace(details={})) is None


def test_of_two_open_sides_the_probe_takes_the_one_where_the_obstacle_ends_in_view():
    from groundstation.vision.pipeline import near_to_edge
    # campaign flight side-3-left-d0 t02: the side box beside the frontal one at its depth, no slit seen
    # between them: near bands to the left edge; on the right the last band is not near
    edges = [0.6, 0.45, 0.3, 0.15, 0.0, -0.15, -0.3, -0.45, -0.6]
    fs = {"edges_tan": edges, "status": ["near"] * 7 + ["unknown"], "free_points": [0] * 7 + [1],
          "near_points": [19, 15, 4, 13, 20, 13, 12, 0], "nearest_m": [1.2] * 7 + [None]}
    free = types.SimpleNamespace(details={"free_space": fs, "lidar_m": [1.5, 1.35, 1.2]})
    assert near_to_edge(free) == {"left": True, "right": False}
    f = {"status": st("blocked", "unknown"), "side_obstacle": {"left": False, "right": False},
         "edge_far": {"left": 0, "right": 0}, "near_to_edge": near_to_edge(free), "paper_side": "left"}
    side, why = choose_probe_side([f])
    assert side == "right" and "frame's edge on the left" in why
    mf = {"status": st("unknown", "blocked"), "side_obstacle": {"left": False, "right": False},
          "edge_far": {"left": 0, "right": 0}, "near_to_edge": {"left": False, "right": True}, "paper_side": "right"}
    assert choose_probe_side([mf])[0] == "left"
    assert near_to_edge(types.SimpleNamespace(details={})) is None


def test_unknown_outward_counts_the_featureless_bands_beside_the_near_obstacles():
    from groundstation.vision.pipeline import unknown_outward
    # side-1-left-d120 #1 (clean, held-out textures): a plain side box 1.2 m behind the frontal one
    # on the left, three bands without a feature between the frontal's near bands and the far wall
    status = ["far", "far", "unknown", "unknown", "unknown", "near", "near", "near",
              "near", "near", "near", "near", "near", "near", "far", "far"]
    near = [0, 0, 0, 0, 0, 5, 5, 10, 19, 19, 26, 13, 7, 2, 0, 0]
    free = [6, 16, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 7, 20]
    assert unknown_outward(_map(status, free, near)) == {"left": 3, "right": 0}
    # unknown bands between near ones (the frontal's own plain patch) are not beside it
    inner = ["far", "near", "unknown", "near", "near", "unknown", "near", "far"]
    assert unknown_outward(_map(inner, [2, 0, 0, 0, 0, 0, 0, 3], [0, 4, 0, 4, 4, 0, 4, 0])) == {"left": 0, "right": 0}
    # a half without a near band: all of its unknown bands count
    assert unknown_outward(_map(["unknown"] * 4 + ["far"] * 4, [0] * 4 + [3] * 4)) == {"left": 4, "right": 0}
    assert unknown_outward(types.SimpleNamespace(details={})) is None


def test_far_depth_is_the_nearest_far_evidence_beside_the_obstacles():
    from groundstation.vision.pipeline import far_depth
    m = _map(["unknown", "far", "unknown", "near", "near", "near", "far", "far"], [0, 7, 0, 0, 0, 0, 6, 7],
             [0, 0, 0, 9, 14, 4, 0, 0])
    m.details["free_space"]["nearest_m"] = [None, 5.2, None, 1.1, 1.2, 1.2, 2.4, 2.5]
    assert far_depth(m) == {"left": 5.2, "right": 2.4}
    m.details["free_space"]["free_points"][1] = 0          # a far band without a free point shows nothing
    assert far_depth(m) == {"left": None, "right": 2.4}
    assert far_depth(types.SimpleNamespace(details={})) is None


def test_of_two_free_sides_alike_the_one_with_fewer_featureless_bands_beside_the_obstacle_is_taken():
    corridors = {"left": (0.925, 6.1, 0.24), "right": (-0.915, 5.7, 0.48)}
    base = fuse_decisions("left", 0.9, "left", 1.0, st("free", "free"), paper_basis="stepped", corridors=corridors)
    assert base.side == "left"                             # without the count: the paper's geometric side
    c = fuse_decisions("left", 0.9, "left", 1.0, st("free", "free"), paper_basis="stepped", corridors=corridors,
                       unknown_outward={"left": 3, "right": 0})
    assert c.side == "right" and "without features" in c.reason
    mirrored = {"left": (0.915, 5.7, 0.48), "right": (-0.925, 6.1, 0.24)}
    assert fuse_decisions("right", 0.9, "right", 1.0, st("free", "free"), paper_basis="stepped", corridors=mirrored,
                          unknown_outward={"left": 0, "right": 3}).side == "left"
    # a clearly larger clearance still comes first (the count only separates sides alike)
    far = {"left": (0.925, 2.4, 0.24), "right": (-0.915, 5.7, 0.48)}
    assert fuse_decisions("left", 0.9, "left", 1.0, st("free", "free"), paper_basis="stepped", corridors=far,
                          unknown_outward={"left": 0, "right": 3}).side == "right"


def test_of_two_open_sides_the_probe_takes_the_deeper_far_evidence_then_fewer_featureless_bands():
    # side-3-right-d120 #4 (clean): the side box 1.2 m behind, seen at 2.4 m on the right, the far wall
    # at 5.2 m on the left; more free points on the right
    f = {"status": st("unknown", "unknown"), "side_obstacle": st(False, False), "edge_far": st(0, 0),
         "far_evidence": st(7, 13), "far_depth": st(5.2, 2.4), "near_to_edge": st(False, False), "paper_side": "right"}
    side, why = choose_probe_side([f])
    assert side == "left" and "deeper" in why
    mf = {k: ({"left": v["right"], "right": v["left"]} if isinstance(v, dict) else MIRROR.get(v, v))
          for k, v in f.items()}
    assert choose_probe_side([mf])[0] == "right"
    f["far_depth"] = st(5.2, 4.8)                          # within the depth's noise: the point counts decide
    assert choose_probe_side([f])[0] == "right"
    # no free evidence either side: the count of plain bands is no evidence for the probe (it follows the
    # frontal box's place in the frame: side-4-left-d60 #2 and side-4-right-d60 #0 show the same counts)
    g = {"status": st("unknown", "unknown"), "side_obstacle": st(False, False), "edge_far": st(0, 0),
         "far_evidence": st(0, 0), "near_to_edge": st(False, False), "unknown_outward": st(2, 4),
         "paper_side": "right"}
    assert choose_probe_side([g])[0] == "right"            # the paper's branch


def test_a_plain_band_between_near_ones_is_no_slit_for_near_to_edge():
    from groundstation.vision.pipeline import near_to_edge
    # campaign flight side-3-left-d0 t02 (session 9): one plain band between the frontal box and the side
    # box beside it on the left, near bands on to the left edge; the right's outermost band without features
    status = ["near", "near", "near", "near", "unknown", "near", "near", "near",
              "near", "near", "near", "near", "near", "near", "near", "unknown"]
    near = [26, 27, 31, 7, 0, 9, 18, 20, 25, 15, 14, 16, 11, 12, 5, 0]
    m = _map(status, [0, 0, 0, 0, 0, 1] + [0] * 10, near)
    assert near_to_edge(m) == {"left": True, "right": False}
    f = {"status": st("blocked", "unknown"), "side_obstacle": st(False, False), "edge_far": st(0, 0),
         "far_evidence": st(0, 0), "near_to_edge": near_to_edge(m), "paper_side": "left"}
    assert choose_probe_side([f])[0] == "right"
    status[4] = "far"                                      # far evidence between them: a slit, the run ends
    assert near_to_edge(m)["left"] is False
