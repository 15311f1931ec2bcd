"""Closed-loop flights that hovered beside a free side: the tracks checked against a steady approach.

The frames are those of campaign flights (stored grey, as the vision sees them; the LIDAR read 150,
135 and 120 cm at the triggers): side-1-left-d0 at 0.3 m/s, trial 1, clean camera, which landed
with "decision none" although its right side was free, and trial 2 of the confirming campaign. Beside the frontal box's
silhouette the flow's coarse pyramid levels dragged the far brick wall's points with the box's edge
(7 px from frame 1 to 2, then 22 px to frame 3): their distances to their neighbours shrank, they
were rejected as contracting, and the only free band of the map went "unknown".
"""

import pathlib

import cv2
import numpy as np
import pytest

from groundstation.vision import Analyzer
from groundstation.vision.tracking import (STEADY_TOLERANCE_PX, STEADY_TOLERANCE_SHARE, follow_steadily,
                                           steady_prediction)

DATA = pathlib.Path(__file__).parent / "data" / "vision"


def texture(h=120, w=200, seed=5):
    rng = np.random.default_rng(seed)
    img = cv2.resize(rng.integers(0, 256, (h // 4, w // 4)).astype(np.uint8), (w, h), interpolation=cv2.INTER_CUBIC)
    return cv2.GaussianBlur(img, (3, 3), 0)


def shifted(img, dx, dy):
    m = np.float32([[1, 0, dx], [0, 1, dy]])
    return cv2.warpAffine(img, m, img.shape[::-1], flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT_101)


def test_the_prediction_continues_each_track_with_the_frames_common_shift():
    p1 = np.array([[10.0, 10.0], [50.0, 20.0], [90.0, 30.0], [130.0, 40.0]])
    p2 = p1 + [[2.0, 0.0], [4.0, 0.0], [6.0, 0.0], [8.0, 0.0]]
    # Frame 3: every track 1 px lower (pitch between the steps), the last one dragged 12 px.
    p3 = p2 + [[2.0, 1.0], [4.0, 1.0], [6.0, 1.0], [20.0, 1.0]]
    ok = np.ones(4, bool)
    predicted, tolerance = steady_prediction(p1, p2, p3, ok, step12_m=0.15, step23_m=0.15)
    # median residual of the four tracks: (0, 1) px
    np.testing.assert_allclose(predicted, p2 + [[2, 1], [4, 1], [6, 1], [8, 1]])
    np.testing.assert_allclose(tolerance, STEADY_TOLERANCE_PX + STEADY_TOLERANCE_SHARE * np.array([2, 4, 6, 8]))
    # A shorter second step (the LIDAR says 10 cm, not 15): the motion is scaled by the steps.
    predicted, _ = steady_prediction(p1, p2, p2 + (p2 - p1) * (2 / 3), ok, step12_m=0.15, step23_m=0.10)
    np.testing.assert_allclose(predicted, p2 + (p2 - p1) * (2 / 3))
    with pytest.raises(ValueError, match="step12_m"):
        steady_prediction(p1, p2, p3, ok, step12_m=0.0, step23_m=0.15)


def test_a_dragged_track_is_followed_again_from_the_prediction_and_the_others_are_kept():
    f1 = texture()
    f2 = shifted(f1, 3.0, 0.0)
    f3 = shifted(f1, 6.0, 0.0)
    ys = np.arange(30.0, 95.0, 16.0)
    p1 = np.c_[np.full_like(ys, 120.0), ys]
    p2 = p1 + [3.0, 0.0]
    truth = p1 + [6.0, 0.0]
    p3 = truth.copy()
    p3[1, 0] += 9.0                      # dragged by a near edge: 12 px instead of 3
    ok = np.ones(len(ys), bool)
    ok[3] = False                        # lost by the flow: stays lost
    q, kept, changed = follow_steadily(f2, f3, p1, p2, p3, ok, step12_m=0.15, step23_m=0.15)
    assert kept.tolist() == [True, True, True, False, True] and changed == 1
    np.testing.assert_allclose(q[kept], truth[kept], atol=0.3)
    np.testing.assert_array_equal(q[[0, 2, 3, 4]], p3[[0, 2, 3, 4]])    # untouched
    # A common shift of every track (the drone yawed between the steps) is no stray motion ...
    q, kept, changed = follow_steadily(f2, shifted(f1, 14.0, 0.0), p1, p2, p1 + [14.0, 0.0], np.ones(len(ys), bool),
                                       step12_m=0.15, step23_m=0.15)
    assert kept.all() and changed == 0
    # ... and a stray track that cannot be followed from its prediction is dropped.
    blank = f3.copy()
    blank[int(ys[1]) - 12:int(ys[1]) + 12, 100:160] = 128
    q, kept, changed = follow_steadily(f2, blank, p1, p2, p3, np.ones(len(ys), bool), step12_m=0.15, step23_m=0.15)
    assert kept.tolist() == [True, False, True, True, True] and changed == 1


def flight(tag):
    return [cv2.imread(str(DATA / f"{tag}_{i}.png"), cv2.IMREAD_GRAYSCALE) for i in (1, 2, 3)]


def decide(tag):
    analyzer = Analyzer()
    for index, (frame, lidar) in enumerate(zip(flight(tag), (150, 135, 120)), start=1):
        analyzer.add(frame, index, lidar)
    return analyzer, analyzer.decide()


def test_the_flight_that_hovered_beside_a_free_side_takes_it():
    analyzer, decision = decide("flight_side1_left_d0")
    # The mission flies a side from 0.35 on; before the check both views hovered (confidence 0).
    assert decision.side == "right" and decision.confidence >= 0.35, decision.reason
    own, mirrored = analyzer.views
    space = own.details["free_space"]["free_space"]
    assert space["status"][15] == "far", space["status"]
    assert own.details["fusion"]["status"]["left"] != "free"     # the side obstacle's side


def test_a_side_obstacle_beyond_the_view_is_not_flown_into():
    # side-1-left-d0, trial 2 of the confirming campaign (seed 3): the side box stands just beyond
    # the frame's left edge, the 0.25 m gap between it and the frontal box shows far wall. Re-
    # following the tracks the flow had LOST there made the leftmost band "far" and a corridor
    # 0.98 m to the left, beyond the view at the boxes' depth, "free": the vision chose the
    # blocked left (the mission's sidestep then went round both boxes). Only tracks the flow kept
    # but sent astray are followed again.
    analyzer, decision = decide("flight_side1_left_d0_t02")
    assert decision.side in ("right", "none"), decision.reason


def test_a_near_band_at_the_edge_of_the_map_blocks_what_lies_beyond_the_view():
    # multi-narrow-gap (the bench's trial 1): the barrier right of a 0.3 m gap fills the map's
    # rightmost bands at 0.85 m; far points through the gap. A corridor centred 0.9 m right
    # cleared the barrier's last band ([-0.51, -0.45] m) and ran on beside it, beyond the view.
    from groundstation.vision.freespace import FAR, NEAR, FreeSpace
    from groundstation.vision.safepath import choose_path

    status = [NEAR] * 12 + [FAR] + [NEAR] * 3
    nearest = [1.2] * 12 + [6.0] + [0.81, 0.83, 0.85]
    n = len(status)
    fs = FreeSpace(np.linspace(0.6, -0.6, n + 1), np.array(status, np.int8), np.array(nearest), np.ones(n),
                   np.array([0 if s == FAR else 10 for s in status]), np.array([4 if s == FAR else 0 for s in status]),
                   2.2)
    path = choose_path(fs, lidar_m=1.2, left_tan=0.6, right_tan=-0.6)
    assert path.side == "none" and not path.sides["right"].free
    assert path.sides["right"].blocked and path.sides["left"].blocked
    # Mirrored: the same on the left.
    mirrored = FreeSpace(np.linspace(0.6, -0.6, n + 1), fs.status[::-1].copy(), fs.nearest_m[::-1].copy(), np.ones(n),
                         fs.n_near[::-1].copy(), fs.n_far[::-1].copy(), 2.2)
    assert choose_path(mirrored, lidar_m=1.2, left_tan=0.6, right_tan=-0.6).side == "none"
    # A far band at the edge (the far wall beside the box) still lets the corridor through.
    status[-3:] = [FAR] * 3
    fs = FreeSpace(fs.edges, np.array(status, np.int8), np.array(nearest[:13] + [6.0] * 3), np.ones(n),
                   np.array([0 if s == FAR else 10 for s in status]), np.array([4 if s == FAR else 0 for s in status]),
                   2.2)
    assert choose_path(fs, lidar_m=1.2, left_tan=0.6, right_tan=-0.6).side == "right"


def test_a_roll_between_the_steps_is_taken_out_of_the_prediction():
    rng = np.random.default_rng(4)
    p1 = rng.uniform(40, 600, (40, 2))
    p2 = p1 + 0.1 * (p1 - [320.0, 180.0])
    step = p2 + (p2 - p1)                               # the same motion again
    angle = np.radians(1.5)                             # and the picture turned by 1.5 degrees
    c = np.array([320.0, 180.0])
    q = step - c
    p3 = np.c_[np.cos(angle) * q[:, 0] - np.sin(angle) * q[:, 1], np.sin(angle) * q[:, 0] + np.cos(angle) * q[:, 1]] + c
    predicted, tolerance = steady_prediction(p1, p2, p3, np.ones(len(p1), bool), step12_m=0.15, step23_m=0.15)
    assert np.abs(predicted - p3).max() < 0.05 < np.abs(step - p3).max() - 5.0
