"""The free-space method on tiny synthetic arrays: depth from ratios, bands, the corridor, the camera.

Exact expectations where the geometry gives them (a pinhole camera stepping towards planes);
each test would fail for a method that ignored the cue it is about.
"""

import json

import cv2
import numpy as np
import pytest

from groundstation.errors import VisionError
from groundstation.vision.camera import (CameraModel, ardrone2_camera, calibrate_camera, get_camera, load_camera,
                                         pinhole_camera, save_camera)
from groundstation.vision.depth import (depth_from_ratio, estimate_depths, inverse_depth_from_ratio,
                                        neighbour_expansion)
from groundstation.vision.freespace import FAR, NEAR, UNKNOWN, FreeSpace, free_space_bands, point_roles
from groundstation.vision.safepath import BEAM_HALF_WIDTH_M, DRONE_WIDTH_M, SIDE_MARGIN_M, choose_path

F = 500.0
CX, CY = 319.5, 179.5


def project(points_xyz, camera_z):
    """Pixels of world points (x right, y down, z forward; m) seen from (0, 0, camera_z)."""
    p = np.asarray(points_xyz, float)
    z = p[:, 2] - camera_z
    return np.c_[CX + F * p[:, 0] / z, CY + F * p[:, 1] / z]


def plane_grid(x0, x1, y0, y1, z, step=0.06):
    xs, ys = np.meshgrid(np.arange(x0, x1 + 1e-9, step), np.arange(y0, y1 + 1e-9, step))
    return np.c_[xs.ravel(), ys.ravel(), np.full(xs.size, z)]


# ----------------------------------------------------------------------------- depth


def test_depth_from_ratio_is_the_pinhole_inverse():
    assert depth_from_ratio(1.25, 0.30) == pytest.approx(1.20)
    assert depth_from_ratio(1.0 + 0.15 / 4.0, 0.15) == pytest.approx(4.0)
    assert inverse_depth_from_ratio(1.1, 0.15) == pytest.approx(2 / 3)
    assert np.isinf(depth_from_ratio(1.0, 0.3)) and np.isinf(depth_from_ratio(0.98, 0.3))
    with pytest.raises(ValueError, match="step_m"):
        depth_from_ratio(1.2, 0.0)


def test_neighbour_expansion_of_a_scaled_and_shifted_grid():
    rng = np.random.default_rng(1)
    a = rng.uniform(0, 400, (40, 2))
    theta = np.radians(2.0)  # roll between frames: distance ratios do not see it
    rot = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    b = 1.25 * a @ rot.T + np.array([7.0, -3.0])
    ratio, sigma = neighbour_expansion(a, b, k=6)
    np.testing.assert_allclose(ratio, 1.25, atol=1e-9)
    assert np.all(sigma > 0) and np.all(sigma < 0.02)  # only the localisation floor: no spread
    one, s1 = neighbour_expansion(a[:1], b[:1])
    assert np.isnan(one).all() and np.isnan(s1).all()


def test_depths_of_two_planes_and_an_outlier():
    near = plane_grid(-0.9, -0.3, -0.2, 0.2, 1.2 + 0.0)   # a box face at 1.2 m from the last frame
    far = plane_grid(0.4, 2.6, -0.9, 0.9, 5.0, step=0.2)  # a wall at 5 m
    world = np.r_[near, far]
    # Frames 1, 2, 3 at 30, 15 and 0 cm before the last position (camera at z = 0 for frame 3).
    p1, p2, p3 = (project(world, -s) for s in (0.30, 0.15, 0.0))
    wrong = len(world) - 1
    p3[wrong] = p1[wrong] + (p1[wrong] - [CX, CY]) * -0.1  # a mismatch that contracts
    est = estimate_depths(p1, p2, p3, step13_m=0.30, step23_m=0.15)
    z = est.depth_m
    n = len(near)
    np.testing.assert_allclose(np.median(z[:n]), 1.2, rtol=0.01)
    np.testing.assert_allclose(np.median(z[n:wrong]), 5.0, rtol=0.05)
    assert not est.inlier[wrong]
    assert est.inlier[:n].mean() > 0.9
    assert np.all(np.isfinite(est.depth_sigma_m[est.inlier]))


def project_from(points_xyz, camera_xyz, yaw_rad=0.0):
    """Pixels of world points seen from ``camera_xyz`` turned by ``yaw_rad`` about the vertical."""
    q = np.asarray(points_xyz, float) - np.asarray(camera_xyz, float)
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    x, z = c * q[:, 0] - s * q[:, 2], s * q[:, 0] + c * q[:, 2]
    return np.c_[CX + F * x / z, CY + F * q[:, 1] / z]


def test_a_point_that_moves_with_no_surface_is_rejected_by_its_own_motion():
    near = plane_grid(-0.5, 0.3, -0.3, 0.3, 1.2, step=0.05)       # the frontal box's face
    far = plane_grid(-3.0, 3.0, -0.9, 0.9, 5.0, step=0.25)        # the wall behind, to the frame's edges
    hidden = (far[:, 0] > -0.5 * 5 / 1.2) & (far[:, 0] < 0.3 * 5 / 1.2) & (np.abs(far[:, 1]) < 0.3 * 5 / 1.2)
    world = np.r_[near, far[~hidden]]
    truth = np.r_[np.full(len(near), 1.2), np.full(int((~hidden).sum()), 5.0)]
    # 30 cm forward while drifting 3 cm to the right and yawing 0.6 degree: the focus of expansion is
    # off the centre and the rotation adds a flow of its own.
    poses = [((-0.03, 0.0, -0.30), np.radians(0.6)), ((-0.015, 0.0, -0.15), np.radians(0.3)), ((0.0, 0.0, 0.0), 0.0)]
    p1, p2, p3 = (project_from(world, c, yaw) for c, yaw in poses)
    seen = (p3[:, 0] > 0) & (p3[:, 0] < 640) & (p3[:, 1] > 0) & (p3[:, 1] < 360)
    p1, p2, p3, truth = p1[seen], p2[seen], p3[seen], truth[seen]
    # A T-junction at the frame's right edge, where a box's silhouette crosses the wall's far edge:
    # its x moves three times as far as the wall's, its y with the wall, and its neighbours are
    # wall points, whose ratios give it a depth its own motion does not fit.
    c1, c2, c3 = (project_from([[2.4, -0.62, 5.0]], c, yaw) for c, yaw in poses)
    c1[:, 0] = c3[:, 0] - 3.0 * (c3[:, 0] - c1[:, 0])
    c2[:, 0] = c3[:, 0] - 1.5 * (c3[:, 0] - c2[:, 0])
    q1, q2, q3 = np.r_[p1, c1], np.r_[p2, c2], np.r_[p3, c3]
    est = estimate_depths(q1, q2, q3, step13_m=0.30, step23_m=0.15)
    assert not est.inlier[-1]
    kept, rejected = est.inlier[:-1], ~est.inlier[:-1]
    error = np.abs(est.inverse_depth[:-1] - 1.0 / truth)
    # Those rejected are the points whose neighbours lie across the box's silhouette (a wall point
    # beside the box took their ratios): their inverse depth was wrong, while what is kept is right.
    assert 0 < rejected.sum() <= 0.05 * len(truth) and est.anchor["motion_rejected"] >= 1
    assert error[rejected].min() > 0.3 and error[kept].max() < 0.2
    np.testing.assert_allclose(np.median(est.depth_m[:len(near)][kept[:len(near)]]), 1.2, rtol=0.01)


def test_the_lidar_anchors_the_scale_when_the_steps_are_wrong():
    face = plane_grid(-0.3, 0.3, -0.3, 0.3, 1.2, step=0.04)  # the frontal box, on the beam
    p1, p2, p3 = (project(face, -s) for s in (0.30, 0.15, 0.0))
    tangents = np.c_[(CX - p3[:, 0]) / F, (CY - p3[:, 1]) / F]
    # Told 24 and 12 cm instead of 30 and 15 (a late frame): depths come out 0.8 times too near...
    told = estimate_depths(p1, p2, p3, step13_m=0.24, step23_m=0.12)
    assert np.median(told.depth_m) == pytest.approx(0.96, rel=0.02)
    # ... and the LIDAR reading of 1.2 m puts them back.
    fixed = estimate_depths(p1, p2, p3, step13_m=0.24, step23_m=0.12, lidar_m=1.2, tangents=tangents)
    assert fixed.anchor["applied"] and fixed.anchor["scale"] == pytest.approx(0.8, rel=0.02)
    assert np.median(fixed.depth_m) == pytest.approx(1.2, rel=0.01)
    right = estimate_depths(p1, p2, p3, step13_m=0.30, step23_m=0.15, lidar_m=1.2, tangents=tangents)
    assert not right.anchor["applied"] and right.anchor["measured_m"] == pytest.approx(1.2, rel=0.01)


# ----------------------------------------------------------------------------- free-space bands


def test_point_roles_keep_only_what_the_flight_can_touch():
    tangents = np.array([[0.0, 0.0], [0.0, 0.5], [0.1, 0.1], [0.1, 0.3], [0.0, 0.0]])
    depth = np.array([1.2, 1.2, 5.0, 5.0, np.nan])
    obstacle, free = point_roles(tangents, depth, pass_depth_m=2.2, altitude_m=0.35)
    # near at the flight's height; near but 0.6 m above; far in the strip; far above it; rejected
    assert obstacle.tolist() == [True, False, False, False, False]
    assert free.tolist() == [False, False, True, False, False]


def test_free_space_bands_near_far_unknown():
    # 4 bands over tangents +0.4 .. -0.4 (left to right), 0.2 each.
    tangents = np.array([[0.35, 0], [0.30, 0], [0.25, 0],       # band 0: three points at 1.5 m
                         [0.10, 0], [0.05, 0], [0.12, 0],       # band 1: far wall
                         [-0.05, 0],                            # band 2: one far point only
                         [-0.30, 0], [-0.25, 0], [-0.35, 0], [-0.38, 0]])  # band 3
    depth = np.array([1.5, 1.6, 1.4, 6.0, 5.0, 7.0, 6.0, 1.3, 6.0, 6.0, 6.0])
    fs = free_space_bands(tangents, depth, left_tan=0.4, right_tan=-0.4, pass_depth_m=2.2, n_bands=4)
    # band 3: one near point among three far ones is still near (a poor-texture box shows little).
    assert fs.status.tolist() == [NEAR, FAR, UNKNOWN, NEAR]
    assert fs.nearest_m[0] == pytest.approx(np.percentile([1.5, 1.6, 1.4], 25))
    assert fs.nearest_m[1] == pytest.approx(np.percentile([6.0, 5.0, 7.0], 25))
    assert np.isnan(fs.nearest_m[2]) and fs.confidence[2] == 0
    assert fs.n_near.tolist() == [3, 0, 0, 1] and fs.n_far.tolist() == [0, 3, 1, 3]
    # With four far points the lone near one is outvoted (a wrong match on the far wall).
    more = free_space_bands(np.r_[tangents, [[-0.36, 0]]], np.r_[depth, 6.0], left_tan=0.4, right_tan=-0.4,
                            pass_depth_m=2.2, n_bands=4)
    assert more.status[3] == FAR
    with pytest.raises(ValueError, match="left_tan"):
        free_space_bands(tangents, depth, left_tan=-0.4, right_tan=0.4, pass_depth_m=2.2)


def test_a_barrel_lens_widens_the_map_beyond_the_nominal_view():
    # The rig's lens sees to tangent 0.764 left, 0.758 right; the nominal view is 0.601 a side.
    nominal, left, right = 0.601, 0.764, -0.758
    w = 2 * nominal / 16
    # A frontal box at 1.2 m up to tangent 0.56 (inside the core's edge band) and the far wall
    # beyond it, where only the lens sees: the side a d0 side obstacle leaves free.
    box = np.c_[np.linspace(-0.3, 0.56, 80), np.zeros(80)]
    wall = np.c_[np.linspace(0.62, 0.75, 10), np.zeros(10)]
    t, z = np.r_[box, wall], np.r_[np.full(80, 1.2), np.full(10, 8.0)]
    fs = free_space_bands(t, z, left_tan=left, right_tan=right, pass_depth_m=2.2, nominal_tan=nominal)
    # 16 bands over the nominal view and 2 more on the left (0.163 / w = 2.2: the remainder widens
    # the outermost band, no sliver at the edge), where free space is seen out to the edge; none
    # on the right, where nothing is seen beyond the nominal view.
    assert len(fs.status) == 18 and fs.edges[0] == left and fs.edges[-1] == pytest.approx(-nominal)
    np.testing.assert_allclose(fs.edges[2:], np.linspace(nominal, -nominal, 17))
    np.testing.assert_allclose(fs.edges[1], nominal + w)
    assert fs.status[:3].tolist() == [FAR, FAR, NEAR] and fs.n_far[:2].sum() == 10
    p = choose_path(fs, lidar_m=1.2, left_tan=fs.edges[0], right_tan=fs.edges[-1])
    assert p.side == "left" and p.offset_m > 0.56 * 1.2 + DRONE_WIDTH_M / 2
    # Capped to the nominal view (the old map) the wall's points fall into the box's edge band,
    # which the box's points make near, and a near edge band blocks everything beyond it: hover.
    capped = free_space_bands(t, z, left_tan=nominal, right_tan=-nominal, pass_depth_m=2.2)
    assert capped.status[0] == NEAR
    assert choose_path(capped, lidar_m=1.2, left_tan=nominal, right_tan=-nominal).side == "none"
    # An outer band without free space (one point: unknown) folds into the band inside it.
    sparse = np.r_[box, [[0.62, 0], [0.64, 0], [0.66, 0], [0.72, 0]]]
    fs2 = free_space_bands(sparse, np.r_[np.full(80, 1.2), np.full(4, 8.0)], left_tan=left, right_tan=right,
                           pass_depth_m=2.2, nominal_tan=nominal)
    assert len(fs2.status) == 17 and fs2.edges[0] == pytest.approx(nominal + w)
    assert fs2.status[0] == FAR and fs2.n_far[0] == 4
    # Near points beyond the nominal view fold in too: as in the old map, they block beyond it.
    fs3 = free_space_bands(np.r_[box, wall], np.r_[np.full(80, 1.2), np.full(10, 1.0)], left_tan=left,
                           right_tan=right, pass_depth_m=2.2, nominal_tan=nominal)
    assert len(fs3.status) == 16 and fs3.status[0] == NEAR and fs3.n_near[0] > 10
    # The mirrored points and lens give the mirrored map.
    m = free_space_bands(-t, z, left_tan=-right, right_tan=-left, pass_depth_m=2.2, nominal_tan=nominal)
    np.testing.assert_allclose(m.edges, -fs.edges[::-1])
    assert m.status.tolist() == fs.status.tolist()[::-1]
    # A camera within the nominal view (a pinhole of 62 degrees) gets the plain 16 bands.
    pin = free_space_bands(t.clip(-0.6, 0.6), z, left_tan=0.6, right_tan=-0.6, pass_depth_m=2.2, nominal_tan=nominal)
    np.testing.assert_allclose(pin.edges, np.linspace(0.6, -0.6, 17))


def space(status, nearest, n_far, *, edge=0.6, pass_depth=2.2):
    n = len(status)
    return FreeSpace(np.linspace(edge, -edge, n + 1), np.array(status, np.int8), np.array(nearest, float),
                     np.ones(n), np.array([3 if s == NEAR else 0 for s in status]), np.array(n_far), pass_depth)


def test_corridor_beside_a_frontal_box_and_a_blocked_side():
    # 8 bands of 0.15 tan; the frontal box (1.2 m) over the middle four; a side box at 1.8 m
    # over the two left bands; the two right bands see the far wall.
    fs = space([NEAR, NEAR, FAR, NEAR, NEAR, FAR, FAR, FAR], [1.8, 1.8, 6, 1.2, 1.2, 6, 6, 6], [0, 0, 2, 0, 0, 9, 9, 9])
    p = choose_path(fs, lidar_m=1.2, left_tan=0.6, right_tan=-0.6)
    assert p.side == "right" and not p.sides["left"].free
    half = DRONE_WIDTH_M / 2 + SIDE_MARGIN_M
    # The box's right edge is at tan -0.15 x 1.2 m = -0.18 m: the corridor starts there.
    assert p.offset_m == pytest.approx(-(0.18 + half), abs=0.011)
    assert p.bearing_deg == pytest.approx(np.degrees(np.arctan(p.offset_m / 2.2)))
    assert p.confidence == pytest.approx(1.0)


def test_a_featureless_side_is_unknown_not_free_and_nothing_free_means_hover():
    fs = space([UNKNOWN, FAR, NEAR, NEAR, FAR, UNKNOWN], [np.nan, 6, 1.2, 1.2, 6, np.nan], [0, 2, 0, 0, 2, 0])
    fs.n_far[:] = [0, 5, 0, 0, 5, 0]
    p = choose_path(fs, lidar_m=1.2, left_tan=0.6, right_tan=-0.6)
    assert p.side == "none" and p.offset_m is None and "hover" in p.reason
    fs.status[0] = FAR
    fs.nearest_m[0] = 6.0
    fs.n_far[0] = 8
    p = choose_path(fs, lidar_m=1.2, left_tan=0.6, right_tan=-0.6)
    assert p.side == "left" and p.offset_m > 0


def test_larger_clearance_wins_and_the_rules_are_mirror_symmetric():
    # Both sides free; the right corridor sees a box at 2.5 m, the left the far wall at 6 m.
    status = [FAR, FAR, FAR, NEAR, NEAR, FAR, FAR, FAR]
    nearest = [6, 6, 6, 1.2, 1.2, 6, 2.5, 2.5]
    n_far = [6, 6, 6, 0, 0, 6, 6, 6]
    p = choose_path(space(status, nearest, n_far), lidar_m=1.2, left_tan=0.6, right_tan=-0.6)
    assert p.side == "left" and "larger clearance" in p.reason
    m = choose_path(space(status[::-1], nearest[::-1], n_far[::-1]), lidar_m=1.2, left_tan=0.6, right_tan=-0.6)
    assert m.side == "right" and m.offset_m == pytest.approx(-p.offset_m)
    assert m.bearing_deg == pytest.approx(-p.bearing_deg) and m.confidence == pytest.approx(p.confidence)


def test_the_lidar_beam_blocks_straight_ahead_even_without_points():
    fs = space([FAR] * 8, [6] * 8, [6] * 8)
    p = choose_path(fs, lidar_m=1.2, left_tan=0.6, right_tan=-0.6)
    half = DRONE_WIDTH_M / 2 + SIDE_MARGIN_M
    assert abs(p.offset_m) == pytest.approx(BEAM_HALF_WIDTH_M + half, abs=0.011)


# ----------------------------------------------------------------------------- camera


def test_camera_round_trip_and_file(tmp_path):
    cam = ardrone2_camera()
    pts = np.array([[10.0, 10.0], [320.0, 180.0], [630.0, 350.0]])
    und = cam.undistort_points(pts)
    assert np.abs(und[0] - pts[0]).max() > 5  # strong barrel distortion at the corner
    np.testing.assert_allclose(cam.distort_points(und), pts, atol=0.05)
    left, right = cam.edge_tangents()
    assert left > 0 > right
    path = tmp_path / "cam.json"
    save_camera(cam, path)
    assert load_camera(path) == cam
    half = get_camera(path, 320, 180)
    assert half.fx == pytest.approx(cam.fx / 2) and half.dist == cam.dist
    assert get_camera(None, 640, 360).fx == pytest.approx(pinhole_camera().fx)
    (tmp_path / "bad.json").write_text("{\"format\": \"other\"}")
    with pytest.raises(VisionError, match="not a camera file"):
        load_camera(tmp_path / "bad.json")
    with pytest.raises(VisionError, match="no such camera file"):
        load_camera(tmp_path / "missing.json")
    with pytest.raises(ValueError, match="dist"):
        CameraModel(640, 360, 500, 500, 320, 180, (0.1, 0.2))


def render_board(camera, rvec, tvec, pattern=(9, 6), square=0.03):
    """A checkerboard seen by a distorted camera: each pixel's ray, undistorted, hits the board."""
    h, w = camera.height, camera.width
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    rays = cv2.undistortPoints(np.c_[xs.ravel(), ys.ravel()].reshape(-1, 1, 2), camera.K,
                               np.asarray(camera.dist)).reshape(-1, 2)
    r, _ = cv2.Rodrigues(np.asarray(rvec, float))
    plane = np.c_[r[:, 0], r[:, 1], np.asarray(tvec, float)]
    uvw = np.c_[rays, np.ones(len(rays))] @ np.linalg.inv(plane).T
    u, v = uvw[:, 0] / uvw[:, 2], uvw[:, 1] / uvw[:, 2]
    cols, rows = pattern[0] + 1, pattern[1] + 1
    iu, iv = np.floor(u / square + 1), np.floor(v / square + 1)
    inside = (iu >= 0) & (iu < cols + 2) & (iv >= 0) & (iv < rows + 2) & (uvw[:, 2] > 0)
    on_board = (iu >= 1) & (iu <= cols) & (iv >= 1) & (iv <= rows)
    dark = on_board & ((iu + iv) % 2 == 0)
    img = np.where(inside, np.where(dark, 30, 225), 128).astype(np.uint8).reshape(h, w)
    return cv2.GaussianBlur(img, (0, 0), 0.8)


TRUTH = CameraModel(640, 360, 420.0, 420.0, 322.0, 178.0, (-0.25, 0.06, 0.0, 0.0, 0.0), "truth")


def board_views(truth=TRUTH):
    """Nine views: the board in each part of a 3x3 grid of the frame, tilted towards the centre
    (three of them reach past the frame's edge and are not found, as happens in practice)."""
    views = []
    for tx in (-0.30, -0.12, 0.06):
        for ty in (-0.16, -0.075, 0.01):
            rvec = (0.3 * np.sign(tx + 0.12), -0.3 * np.sign(ty + 0.075), 0.05)
            views.append(render_board(truth, rvec, (tx, ty, 0.40)))
    return views


def test_calibrate_camera_recovers_known_intrinsics_and_distortion(tmp_path):
    truth = TRUTH
    frames = board_views()
    cam, used = calibrate_camera(frames, pattern=(9, 6), square_m=0.03)
    assert len(used) >= 6
    assert cam.fx == pytest.approx(420, rel=0.01) and cam.fy == pytest.approx(420, rel=0.01)
    assert cam.cx == pytest.approx(322, abs=3) and cam.cy == pytest.approx(178, abs=3)
    # The distortion matters through what it does to a point: compare the undistorted corners.
    seen = np.array([[80.0, 50.0], [560.0, 310.0], [520.0, 70.0], [320.0, 180.0]])
    np.testing.assert_allclose(cam.undistort_points(seen), truth.undistort_points(seen), atol=1.5)
    assert cam.rms_px < 0.5
    blank = [np.full((360, 640), 128, np.uint8)] * 3
    with pytest.raises(VisionError, match="found in 0 of 3"):
        calibrate_camera(blank)


def test_calibrate_camera_command(tmp_path, capsys):
    from groundstation.cli import main

    paths = []
    for i, view in enumerate(board_views()):
        paths.append(str(tmp_path / f"b{i}.png"))
        cv2.imwrite(paths[-1], view)
    out = tmp_path / "camera.json"
    assert main(["calibrate-camera", *paths, "--pattern", "9x6", "--square-mm", "30", "--out", str(out), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["fx"] == pytest.approx(420, rel=0.02) and len(printed["used"]) == 6
    assert load_camera(out).fx == pytest.approx(printed["fx"])
    assert main(["calibrate-camera", paths[0], "--pattern", "nine", "--out", str(out)]) != 0
    assert "pattern" in capsys.readouterr().err
    assert main(["calibrate-camera", str(tmp_path / "none.png"), "--out", str(out)]) != 0
    assert "no such file" in capsys.readouterr().err
