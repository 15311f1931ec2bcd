"""Shared tracks of the fused method: the flow (left/right alike), bucketing, the geometric tie-break."""

import itertools

import cv2
import numpy as np
import pytest

from groundstation.vision import Analyzer, analyze
from groundstation.vision.freespace import FAR, NEAR, UNKNOWN, FreeSpace, point_roles
from groundstation.vision.fused import EXTENT_MARGIN_M, fuse_decisions
from groundstation.vision.safepath import frontal_extent
from groundstation.vision.tracking import BUCKET_POINTS, bucket, follow, trackability

MIRROR = {"left": "right", "right": "left", "none": "none"}


def texture(h=120, w=200, seed=3):
    rng = np.random.default_rng(seed)
    img = cv2.resize(rng.integers(0, 256, (h // 4, w // 4)).astype(np.uint8), (w, h), interpolation=cv2.INTER_CUBIC)
    return cv2.GaussianBlur(img, (3, 3), 0)


def expanded(img, factor):
    h, w = img.shape
    c = ((w - 1) / 2.0, (h - 1) / 2.0)
    m = cv2.getRotationMatrix2D(c, 0.0, factor)
    return cv2.warpAffine(img, m, (w, h), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT_101), m


# ----------------------------------------------------------------------------- the flow


def test_points_near_either_edge_are_followed_alike_and_mirror_exactly():
    a = texture()
    b, m = expanded(a, 1.03)
    h, w = a.shape
    ys = np.arange(20, 100, 10.0)
    pts = np.r_[np.c_[np.full_like(ys, 8.0), ys], np.c_[np.full_like(ys, w - 9.0), ys]]
    q, ok = follow(a, b, pts)
    truth = pts @ m[:, :2].T + m[:, 2]
    inside = (truth[:, 0] >= 0) & (truth[:, 0] <= w - 1)
    left, right = pts[:, 0] < w / 2, pts[:, 0] > w / 2
    assert ok[left & inside].sum() >= 6 and ok[right & inside].sum() >= 6
    assert np.abs(q[ok] - truth[ok]).max() < 1.0
    # The mirrored frames give the mirrored tracks, exactly (OpenCV's own flow does not: on a
    # 10 % expansion of one texture it followed 15 of 16 points 20 px from the left edge, and 9
    # of the same 16 in the frames flipped left to right).
    fa, fb = np.ascontiguousarray(a[:, ::-1]), np.ascontiguousarray(b[:, ::-1])
    mp = np.c_[(w - 1) - pts[:, 0], pts[:, 1]]
    mq, mok = follow(fa, fb, mp)
    assert mok.tolist() == ok.tolist()
    np.testing.assert_allclose(mq[ok, 0], (w - 1) - q[ok, 0], atol=1e-4)
    np.testing.assert_allclose(mq[ok, 1], q[ok, 1], atol=1e-4)


def test_follow_without_points():
    a = texture()
    q, ok = follow(a, a, np.zeros((0, 2)))
    assert q.shape == (0, 2) and ok.shape == (0,)


# ----------------------------------------------------------------------------- bucketing


def test_bucketing_caps_each_cell_keeps_sparse_points_and_drops_duplicates():
    rng = np.random.default_rng(1)
    dense = rng.uniform([300, 160], [331, 191], (50, 2))    # within a few cells at the centre
    sparse = np.array([[20.0, 20.0], [600.0, 300.0], [600.4, 300.3]])  # the last a duplicate
    pts = np.r_[dense, sparse]
    keep = bucket(pts, (360, 640), cell_px=32, per_cell=2)
    kept = set(keep.tolist())
    assert {50, 51} <= kept and 52 not in kept
    assert keep.tolist() == sorted(keep.tolist())
    cells = {}
    for i in keep:
        c = tuple(np.floor((pts[i] - [319.5, 179.5]) / 32).astype(int))
        cells[c] = cells.get(c, 0) + 1
    assert max(cells.values()) <= 2
    # The highest scores of a cell win.
    two = np.array([[100.0, 100.0], [101.0, 104.0], [103.0, 102.0]])
    assert bucket(two, (360, 640), score=[0.1, 0.9, 0.5], per_cell=1).tolist() == [1]
    assert bucket(np.zeros((0, 2)), (360, 640)).shape == (0,)


def test_trackability_prefers_corners_to_flat_areas():
    img = np.zeros((60, 60), np.uint8)
    img[30:, 30:] = 200
    s = trackability(img, [[30, 30], [10, 10]])
    assert s[0] > 10 * max(s[1], 1e-9)


def test_the_fused_method_tracks_once_and_detects_nothing_after_frame3(monkeypatch):
    from groundstation.vision import pipeline

    calls = []
    real = pipeline.detect_features
    monkeypatch.setattr(pipeline, "detect_features", lambda *a, **k: calls.append(1) or real(*a, **k))
    frames = [expanded(texture(180, 320), f)[0] for f in (1.0, 1.02, 1.04)]
    a = Analyzer()
    views = 2 if a.symmetric else 1   # the mirror-exact method analyses the frames and their mirror alike
    a.add(frames[0], 1)
    a.add(frames[1], 2)
    a.join()                          # the mirror's view runs on its own thread
    assert len(calls) == 2 * views
    a.add(frames[2], 3)
    d = a.decide()
    a.join()
    assert len(calls) == 2 * views    # nothing detected after frame 3, in either view
    assert d.method == "fused"
    # Both branches classified the same tracks.
    assert d.details["paper"]["tracks"] == d.details["free_space"]["tracks"]
    assert d.details["free_space"]["tracks"] <= BUCKET_POINTS * (320 // 32 + 2) * (180 // 32 + 2)
    assert d.timings_ms["after_frame3"] >= d.timings_ms["free_space.after_frame3"]


# ----------------------------------------------------------------------------- the tie-break


def test_obstacles_must_be_nearer_than_the_passage_depth_beyond_their_uncertainty():
    t = np.zeros((3, 2))
    z = np.array([2.0, 2.0, 1.2])
    sz = np.array([0.05, 0.3, 0.3])
    obstacle, _ = point_roles(t, z, pass_depth_m=2.2, depth_sigma_m=sz)
    assert obstacle.tolist() == [True, False, True]


def test_frontal_extent_measures_the_offset_within_the_bands():
    n = 8
    status = np.array([FAR, FAR, NEAR, NEAR, NEAR, NEAR, FAR, FAR], np.int8)
    fs = FreeSpace(np.linspace(0.6, -0.6, n + 1), status, np.full(n, 1.2), np.ones(n),
                   np.where(status == NEAR, 3, 0), np.where(status == FAR, 5, 0), 2.2)
    t = np.array([[0.25, 0.0], [0.1, 0.0], [-0.2, 0.0], [-0.28, 0.0], [0.5, 0.0]])
    z = np.array([1.2, 1.2, 1.2, 1.2, 1.2])
    ext = frontal_extent(fs, t, z, np.array([True, True, True, True, True]))
    # The point at tangent 0.5 lies in a far band: not the frontal obstacle.
    assert ext["left"] == pytest.approx(0.3) and ext["right"] == pytest.approx(0.336)


def corridors(lo, lc, le, ro, rc, re):
    return {"left": (lo, lc, le), "right": (-ro, rc, re)}


def test_two_free_sides_the_larger_clearance_then_the_shorter_way_round():
    free = {"left": "free", "right": "free"}
    # The paper says left (a point-count basis); the right is clearly clearer: right.
    c = fuse_decisions("left", 0.8, "right", 0.7, free, paper_basis="evidence",
                       corridors=corridors(0.9, 2.4, 0.4, 0.9, 5.0, 0.4))
    assert (c.side, c.source) == ("right", "free-space") and "clearance" in c.reason
    # Equal clearances and band sidesteps; the obstacle reaches farther left: right.
    c = fuse_decisions("left", 0.8, "left", 0.7, free, paper_basis="ratio",
                       corridors=corridors(0.9, 5.0, 0.45, 0.9, 5.0, 0.35))
    assert c.side == "right" and "shorter way round" in c.reason
    # A geometric basis of the paper's stands when the geometry cannot tell.
    tiny = EXTENT_MARGIN_M / 3
    c = fuse_decisions("left", 0.8, "left", 0.7, free, paper_basis="stepped",
                       corridors=corridors(0.9, 5.0, 0.40 + tiny, 0.9, 5.0, 0.40))
    assert (c.side, c.source) == ("left", "paper")
    # ... a point-count basis does not: the slightest geometric difference decides.
    c = fuse_decisions("left", 0.8, "left", 0.7, free, paper_basis="evidence",
                       corridors=corridors(0.9, 5.0, 0.40 + tiny, 0.9, 5.0, 0.40))
    assert c.side == "right"
    with pytest.raises(ValueError, match="corridors"):
        fuse_decisions("left", 0.8, "left", 0.7, free, corridors={"left": (1, 2)})


def test_the_tie_break_is_its_own_mirror_image():
    free = {"left": "free", "right": "free"}
    values = [(0.9, 5.0, 0.4), (0.9, 5.0, 0.43), (0.95, 5.0, 0.41), (0.9, 2.5, 0.4), (0.85, 5.1, None)]
    for (lv, rv), basis, ps in itertools.product(itertools.product(values, values), ("stepped", "evidence", "ratio"),
                                                 ("left", "right")):
        cor = {"left": lv, "right": (-rv[0], rv[1], rv[2])}
        mir = {"left": rv, "right": (-lv[0], lv[1], lv[2])}
        c = fuse_decisions(ps, 0.6, "none", 0.0, free, paper_basis=basis, corridors=cor)
        m = fuse_decisions(MIRROR[ps], 0.6, "none", 0.0, free, paper_basis=basis, corridors=mir)
        if lv == rv and basis != "stepped":
            continue  # an exact tie: nothing that mirrors can break it
        assert m.side == MIRROR[c.side], (lv, rv, basis, ps)


def test_a_symmetric_textured_scene_and_its_mirror():
    # A textured wall far away, a textured panel in front, the drone 6 cm right of its centre:
    # the left is the shorter way round on the scene, the right on its mirror.
    from groundstation.vision.decision import focal_length_px

    w, h = 320, 180
    far = texture(h, w, seed=5)
    f = focal_length_px(w)
    frames = []
    for z_near in (1.5, 1.35, 1.2):
        img = far.copy()
        x0 = int(round((w - 1) / 2 + f * (-0.3 - 0.06) / z_near))
        x1 = int(round((w - 1) / 2 + f * (0.3 - 0.06) / z_near))
        panel = cv2.resize(texture(60, 80, seed=9), (x1 - x0, int(f * 0.8 / z_near)))
        y0 = (h - panel.shape[0]) // 2
        img[y0:y0 + panel.shape[0], x0:x1] = panel
        frames.append(img)
    d = analyze(*frames)
    m = analyze(*[np.ascontiguousarray(im[:, ::-1]) for im in frames])
    assert m.side == MIRROR[d.side]


def test_the_lesser_of_two_obstacle_regions_needs_the_map_to_show_it_free():
    # A wall with a gap narrower than the drone: the paper picks the lesser obstacle region.
    for status, side in (({"left": "unknown", "right": "unknown"}, "none"),
                         ({"left": "blocked", "right": "unknown"}, "none"),
                         ({"left": "unknown", "right": "free"}, "right"),
                         ({"left": "free", "right": "unknown"}, "left")):
        c = fuse_decisions("left", 0.5, "none" if "free" not in status.values() else side, 0.6, status,
                           paper_seen_free=False)
        assert c.side == side, status
        m = fuse_decisions("right", 0.5, "none" if "free" not in status.values() else MIRROR[side], 0.6,
                           {"left": status["right"], "right": status["left"]}, paper_seen_free=False)
        assert m.side == MIRROR[side]
