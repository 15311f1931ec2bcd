"""The cruise watch (vision.watch): what lies in the hull's way beside the LIDAR's beam, from frames of a
forward flight drawn here as textured planes seen by a pinhole camera (no rig needed)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from groundstation.vision.watch import MIN_POINTS, CruiseWatch, Sighting, corridor_sighting

W, H, HFOV = 640, 360, 62.0
F = (W / 2) / math.tan(math.radians(HFOV / 2))
CX, CY = (W - 1) / 2.0, (H - 1) / 2.0
def _texture(seed: int, size_m: float, px_per_m: float, blob_m: float):
    """Random blobs about ``blob_m`` across on a square ``size_m`` wide, ``px_per_m`` texels a metre."""
    rng = np.random.default_rng(seed)
    n, cells = int(size_m * px_per_m), max(2, int(size_m / blob_m))
    tex = cv2.resize(rng.uniform(0, 255, (cells, cells)).astype(np.float32), (n, n), interpolation=cv2.INTER_CUBIC)
    return np.clip(tex, 0, 255).astype(np.uint8), px_per_m


# texels about a pixel where they are seen: the wall 6.7 to 7 m away, the box 1.3 to 1.6 m
WALL, BOX = _texture(1, 16.0, 80.0, 0.12), _texture(2, 4.0, 330.0, 0.03)


def _plane(texture, depth_m):
    """The picture of a fronto-parallel textured plane at ``depth_m``, its texture centred on the axis."""
    tex, px_per_m = texture
    a = px_per_m * depth_m / F
    tc = (tex.shape[1] - 1) / 2.0
    m = np.array([[a, 0.0, tc - a * CX], [0.0, a, tc - a * CY]])
    return cv2.warpAffine(tex, m, (W, H), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REFLECT)


def frame(x_m: float, *, box=None, wall_x_m: float = 7.0) -> np.ndarray:
    """The camera at ``x_m`` looking along +x: a far wall at ``wall_x_m`` and, with ``box = (front_x_m,
    right_y_m, left_y_m)``, a box face from right_y_m to left_y_m (m, positive left), 1.5 m tall about
    the camera's height."""
    img = _plane(WALL, wall_x_m - x_m)
    if box is not None:
        front, right, left = box
        z = front - x_m
        u = np.arange(W)
        lateral = (CX - u) * z / F
        v = np.arange(H)
        height = (CY - v) * z / F
        mask = ((lateral >= right) & (lateral <= left))[None, :] & (np.abs(height) <= 0.75)[:, None]
        img = np.where(mask, _plane(BOX, z), img)
    return img


def _watch(box, *, xs=(0.0, 0.15, 0.30), half_width_m=0.36, within_m=1.5, mirror=False):
    w = CruiseWatch()
    out = None
    for x in xs:
        img = frame(x, box=box)
        out = w.add(img[:, ::-1].copy() if mirror else img, x, half_width_m=half_width_m, within_m=within_m)
    return out


def test_a_box_beside_the_beam_inside_the_hulls_width_is_seen_with_its_inner_edge():
    # the box's face 1.3 m ahead of the last frame, from 0.2 to 0.8 m right of the beam: the LIDAR misses it
    s = _watch((1.6, -0.8, -0.2))
    assert isinstance(s, Sighting) and s.blocked and s.points >= MIN_POINTS
    assert 0.9 < s.nearest_m < 1.5
    assert -0.36 <= s.right_m <= s.left_m < 0.0
    # the inner edge (what the slide clears) never farther out than the true one; nearer in is only a
    # longer slide (a silhouette corner's point, judged near, lies nearer the axis)
    assert -0.24 <= s.left_m <= -0.05
    assert s.step13_m == pytest.approx(0.30) and s.step23_m == pytest.approx(0.15)


def test_the_mirror_image_gives_the_mirrored_sighting():
    s, m = _watch((1.6, -0.8, -0.2)), _watch((1.6, -0.8, -0.2), mirror=True)
    assert m.blocked and m.right_m > 0.0
    assert (m.left_m, m.right_m) == pytest.approx((-s.right_m, -s.left_m), abs=0.05)


@pytest.mark.parametrize("box, why", [
    ((1.6, -1.2, -0.5), "beside the hull's width"),
    (None, "only the far wall"),
    ((2.6, -0.8, -0.2), "farther than within_m: the triggers' to find"),
])
def test_what_is_not_in_the_hulls_way_is_no_sighting(box, why):
    s = _watch(box)
    assert s is not None and not s.blocked, why
    assert s.tracks > 100, "the watch saw the scene"


def test_a_box_across_the_beam_is_seen_on_both_sides():
    s = _watch((1.6, -0.3, 0.3))
    assert s.blocked and s.left_m > 0.0 > s.right_m


def test_the_first_two_frames_and_short_steps_give_no_sighting():
    w = CruiseWatch()
    assert w.add(frame(0.0), 0.0, half_width_m=0.36, within_m=1.5) is None
    assert w.add(frame(0.15), 0.15, half_width_m=0.36, within_m=1.5) is None
    assert w.add(frame(0.15), 0.16, half_width_m=0.36, within_m=1.5) is None   # 16 cm over three frames
    w.reset()
    assert w.frames == 0


def test_bad_input_is_a_clear_value_error():
    w = CruiseWatch()
    w.add(frame(0.0), 0.5, half_width_m=0.36, within_m=1.5)
    with pytest.raises(ValueError, match="behind the previous frame"):
        w.add(frame(0.0), 0.2, half_width_m=0.36, within_m=1.5)
    with pytest.raises(ValueError, match="finite"):
        w.add(frame(0.0), float("nan"), half_width_m=0.36, within_m=1.5)
    with pytest.raises(ValueError):
        w.add(np.zeros((0, 0), np.uint8), 0.6, half_width_m=0.36, within_m=1.5)
    with pytest.raises(ValueError, match="must be > 0"):
        corridor_sighting(np.zeros((0, 2)), np.zeros(0), half_width_m=0.0, within_m=1.5)
    with pytest.raises(ValueError, match="points"):
        corridor_sighting(np.zeros((3, 2)), np.zeros(2), half_width_m=0.3, within_m=1.5)


def test_corridor_sighting_keeps_only_near_points_at_the_drones_height_in_the_hulls_width():
    # (tangent left, tangent up), depth
    pts = [((-0.15, 0.0), 1.2),     # 0.18 m right at 1.2 m: in the way
           ((-0.10, 0.1), 1.0),     # 0.10 m right, 0.1 m up: in the way
           ((-0.50, 0.0), 1.2),     # 0.6 m right: beside the hull
           ((-0.10, -0.8), 1.0),    # 0.8 m below: the floor
           ((0.05, 0.0), 2.5),      # beyond within_m
           ((-0.12, 0.0), np.nan)]  # rejected
    t = np.array([p[0] for p in pts])
    z = np.array([p[1] for p in pts])
    s = corridor_sighting(t, z, half_width_m=0.36, within_m=1.5, min_points=2)
    assert s.points == 2 and s.blocked
    assert not corridor_sighting(t, z, half_width_m=0.36, within_m=1.5).blocked   # MIN_POINTS by default
    assert s.left_m == pytest.approx(-0.10) and s.right_m == pytest.approx(-0.18)
    assert s.tracks == 5
    empty = corridor_sighting(t[2:], z[2:], half_width_m=0.36, within_m=1.5)
    assert empty.points == 0 and empty.nearest_m is None and not empty.blocked
