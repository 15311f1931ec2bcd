"""groundstation.vision end to end: a synthetic expansion, and golden values on one rendered scene.

The rendered frames (groundstation/tests/data/vision/, from hilrig.world's catalogue, see
scenes.json) are stored so that these tests do not depend on the rig.
"""

import json
import math
import pathlib

import cv2
import numpy as np
import pytest

from groundstation.errors import VisionError
from groundstation.vision import (FREE, LEFT, MIDDLE, OBSTACLE, RIGHT, Analyzer, analyze,
                                  annotate, as_gray, available_detectors)

DATA = pathlib.Path(__file__).parent / "data" / "vision"


def load(tag):
    frames = [cv2.imread(str(DATA / f"{tag}_{i}.png")) for i in (1, 2, 3)]
    assert all(f is not None for f in frames)
    return frames


def synthetic_frames(near_side="left", size=(360, 640)):
    """Three frames of a far textured wall and a near textured panel on one side.

    The camera moves straight ahead: the wall (5 m) expands by 5/4.85 and 5/4.7 about the image
    centre, the panel (1.5 m at frame 1) by 150/135 and 150/120, as the pinhole model says.
    """
    h, w = size
    rng = np.random.default_rng(7)
    wall = cv2.equalizeHist(cv2.GaussianBlur(rng.integers(0, 256, (h, w), dtype=np.uint8), (0, 0), 3.0))
    panel = cv2.equalizeHist(cv2.GaussianBlur(rng.integers(0, 256, (h, w), dtype=np.uint8), (0, 0), 3.0))
    cx, cy = (w - 1) / 2, (h - 1) / 2
    x0, x1 = (20, 250) if near_side == "left" else (w - 250, w - 20)
    mask = np.zeros((h, w), np.uint8)
    mask[60:300, x0:x1] = 255
    frames = []
    for z_wall, z_panel in ((500, 150), (485, 135), (470, 120)):
        out = []
        for img, s in ((wall, 500 / z_wall), (panel, 150 / z_panel), (mask, 150 / z_panel)):
            m = np.float32([[s, 0, cx - s * cx], [0, s, cy - s * cy]])
            out.append(cv2.warpAffine(img, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT))
        frame = np.where(out[2] > 127, out[1], out[0])
        frames.append(cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR))
    return frames, out[2] > 127  # the panel's pixels in frame 3


@pytest.mark.parametrize("near,expected", [("left", "right"), ("right", "left")])
def test_synthetic_expansion_avoids_the_near_panel(near, expected):
    frames, panel = synthetic_frames(near)
    d = analyze(*frames, method="paper")
    assert d.side == expected
    assert (d.bearing_deg < 0) == (expected == "right")
    x, y = np.round(d.points).astype(int).T
    on_panel = panel[y, x]
    # Away from its border (where pairs straddle the depth edge), the panel's points are
    # obstacle points; the far wall's points on the other side are free points.
    inner = cv2.erode(panel.astype(np.uint8), np.ones((25, 25), np.uint8))[y, x] > 0
    assert inner.sum() >= 20
    assert (d.labels[inner] == OBSTACLE).mean() > 0.9
    far_side = (d.sections == (RIGHT if near == "left" else LEFT)) & ~on_panel
    assert far_side.sum() >= 20
    assert (d.labels[far_side] == FREE).mean() > 0.9
    sep = d.details["separations"]
    assert sep["15cm"]["initial_classes"][near] == "obstacle"
    assert sep["30cm"]["initial_classes"][expected] == "free"
    assert d.details["fusion"]["agree"]


# ---------------------------------------------------------------- golden values, rendered scene
# side-1-left-d0 (exact approach): frontal box ahead, side box aligned on its left; the only free
# side is the right. Values recorded with OpenCV 5.1 SIFT; tolerances allow other CPUs' rounding.
GOLDEN = {"side": "right", "bearing_deg": -27.6, "tracks": 124, "target_x": 598}


def test_golden_rendered_scene():
    meta = json.loads((DATA / "scenes.json").read_text())["side1_left_d0"]
    assert meta["free_sides"] == ["right"]
    d = analyze(*load("side1_left_d0"), method="paper")
    assert d.side == GOLDEN["side"] == meta["preferred_side"]
    assert d.bearing_deg == pytest.approx(GOLDEN["bearing_deg"], abs=2.0)
    assert d.target_px[0] == pytest.approx(GOLDEN["target_x"], abs=15)
    assert d.details["tracks"] == pytest.approx(GOLDEN["tracks"], rel=0.15)
    assert d.details["fusion"] == {"side": "right", "agree": True, "source": "both"}
    for sep in ("15cm", "30cm"):
        assert d.details["separations"][sep]["initial_classes"]["left"] == "obstacle"
        assert d.details["separations"][sep]["initial_classes"]["right"] == "free"
    assert d.confidence >= 0.9
    # The hull rule ran on the middle section (the frontal box) and judged it an obstacle.
    assert d.details["hulls"]["middle"]["verdict"] == "obstacle"
    # Points of the left section (side box) are obstacle points.
    assert (d.labels[d.sections == LEFT] == OBSTACLE).mean() > 0.8


def test_golden_texture_less_frontal_obstacle():
    d = analyze(*load("frontal4"), method="paper")
    assert d.side in ("left", "right")
    # The texture-less box gives (almost) no points; the free region around it decides.
    assert (d.sections == MIDDLE).sum() <= 5
    assert d.counts()["free"] > 40
    assert abs(d.bearing_deg) > 10  # aims beyond the box, not at its blank face


def test_other_detectors_and_baseline_run_on_the_scene():
    frames = load("side1_left_d0")
    for det in available_detectors():
        d = analyze(*frames, detector=det)
        assert d.detector == det and d.side in ("left", "right", "none")
        assert len(d.labels) == len(d.points) == len(d.sections)
    b = analyze(*frames, method="baseline")
    assert b.method == "baseline" and b.details["growth"] > 1.0
    # Its hull covers the side box and the frontal box, centroid left of centre: avoid right.
    assert b.side == "right"


def test_analyzer_is_incremental_and_equals_analyze():
    frames = load("side1_left_d0")
    a = Analyzer(method="paper")
    a.add(frames[0], 1)
    with pytest.raises(ValueError, match="index: frame 2 is expected"):
        a.add(frames[2], 3)
    a.add(frames[1], 2)
    assert "match12" in a._timings  # 1->2 already done before frame 3 arrives
    with pytest.raises(ValueError, match="decide"):
        a.decide()
    a.add(frames[2], 3)
    d = a.decide()
    ref = analyze(*frames, method="paper")
    assert d.side == ref.side and d.target_px == ref.target_px
    np.testing.assert_array_equal(d.labels, ref.labels)
    for k in ("features3", "match23", "classify", "path", "after_frame3"):
        assert d.timings_ms[k] >= 0
    assert d.timings_ms["after_frame3"] == pytest.approx(
        d.timings_ms["features3"] + d.timings_ms["match23"] + d.timings_ms["classify"] + d.timings_ms["path"])
    # Frame 1 again starts a new approach.
    a.add(frames[0], 1)
    with pytest.raises(ValueError):
        a.decide()


def test_frame_checks():
    frames = load("side1_left_d0")
    with pytest.raises(VisionError, match="frame2 is 320x180 but frame1 is 640x360"):
        analyze(frames[0], cv2.resize(frames[1], (320, 180)), frames[2])
    with pytest.raises(ValueError, match="frame1"):
        analyze(np.zeros((10, 10, 3, 2)), frames[1], frames[2])
    with pytest.raises(ValueError, match="frame3: the image is empty"):
        analyze(frames[0], frames[1], np.zeros((0, 5), np.uint8))
    with pytest.raises(ValueError, match="detector"):
        analyze(*frames, detector="magic")
    with pytest.raises(ValueError, match="method"):
        analyze(*frames, method="magic")
    g = as_gray(np.full((20, 20), 0.5))
    assert g.dtype == np.uint8 and g[0, 0] == 128


def test_json_and_annotation():
    frames = load("side1_left_d0")
    d = analyze(*frames)
    j = json.loads(d.to_json())
    assert j["side"] == "right" and j["target_px"] == [round(v, 1) for v in d.target_px]
    assert len(j["points"]) == len(d.points)
    assert math.isfinite(j["bearing_deg"])
    img = annotate(frames[2], d)
    assert img.shape == (400, 640, 3) and img.dtype == np.uint8
    none = analyze(*[np.full((360, 640, 3), 90, np.uint8)] * 3)
    assert none.side == "none" and json.loads(none.to_json())["target_px"] is None
    assert annotate(frames[2], none).shape == (400, 640, 3)


def test_frames_without_forward_motion_give_no_decision():
    frames = load("side1_left_d0")
    same = analyze(frames[0], frames[0], frames[0])
    assert same.side == "none" and "no forward motion" in same.reason
    shifted = analyze(*[np.roll(frames[0], 6 * k, axis=1) for k in range(3)])
    assert shifted.side == "none" and "no forward motion" in shifted.reason
    backwards = analyze(*frames[::-1])
    assert backwards.side == "none" and "capture order" in backwards.reason
