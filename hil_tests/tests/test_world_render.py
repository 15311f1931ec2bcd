"""Renderer and LIDAR geometry on tiny synthetic worlds with exact expectations."""

import math

import cv2
import numpy as np
import pytest

from hilrig.world import Box, Camera, Pose, Room, Surface, World, lidar_distance, render

CAM = Camera()
GREY = Surface.uniform((128, 128, 128))


def plain_room(**kw):
    return Room(size=(10.0, 9.8, 4.0), **kw)


def world_with(*boxes, room=None):
    return World(room=room or plain_room(), boxes=tuple(boxes))


def front_box(distance, width=0.6, height=2.0, y=0.0, surface=GREY, start_x=1.0, depth=0.4):
    """A box whose front face is ``distance`` ahead of a camera at x = start_x."""
    return Box((start_x + distance + depth / 2, y, 0.0), (depth, width, height), surface)


def stripes_texture(tmp_path, size=256, columns=(64, 192), width=8):
    img = np.full((size, size, 3), 255, np.uint8)
    for c in columns:
        img[:, c - width // 2:c + width // 2] = 0
    path = tmp_path / "stripes.png"
    cv2.imwrite(str(path), img)
    return str(path)


def test_camera_intrinsics_match_the_field_of_view():
    assert CAM.fx == pytest.approx(320.0 / math.tan(math.radians(31.0)))
    assert CAM.cx == 319.5 and CAM.cy == 179.5
    # the outer edges of the outer pixels are at +-31 degrees
    assert CAM.bearing_deg(-0.5) == pytest.approx(31.0)
    assert CAM.bearing_deg(639.5) == pytest.approx(-31.0)
    assert CAM.vfov_deg == pytest.approx(2 * math.degrees(math.atan(180.0 / CAM.fx)))


def test_depth_label_and_lidar_of_a_box_straight_ahead():
    world = world_with(front_box(2.5))
    pose = Pose(1.0, 0.0, 1.0)
    r = render(world, pose)
    assert r.image.shape == (360, 640, 3) and r.image.dtype == np.uint8
    assert r.depth.shape == (360, 640) and r.depth.dtype == np.float32
    assert r.labels.dtype == np.int16
    centre = r.depth[179:181, 319:321]
    assert np.all(np.abs(centre - 2.5) < 1e-3)
    assert np.all(r.labels[179:181, 319:321] == 0)
    assert r.labels[5, 5] == -1 and r.labels[180, 5] == -1
    assert lidar_distance(world, pose) == pytest.approx(2.5, abs=1e-9)


def test_depth_is_along_the_optical_axis_not_the_ray():
    world = World(room=Room(size=(10.0, 30.0, 4.0)))  # wide: only the front wall, 9 m ahead
    r = render(world, Pose(1.0, 0.0, 2.0))
    wall = r.depth[150:210, :]  # rows that see the front wall, not floor or ceiling
    assert np.all(np.abs(wall - 9.0) < 1e-3)


def test_lidar_with_yaw_hits_the_wall_geometrically():
    world = world_with()
    pose = Pose(5.0, 0.0, 1.0, yaw_deg=30.0)
    # the front wall is 5 m ahead in x: 5 / cos 30; the left wall 4.9 m away in y: 4.9 / sin 30
    assert lidar_distance(world, pose) == pytest.approx(5.0 / math.cos(math.radians(30)), abs=1e-9)
    pose = Pose(5.0, 0.0, 1.0, yaw_deg=80.0)
    assert lidar_distance(world, pose) == pytest.approx(4.9 / math.sin(math.radians(80)), abs=1e-9)
    pose = Pose(5.0, 0.0, 1.0, pitch_deg=-30.0)  # nose down: the floor, 1 m below
    assert lidar_distance(world, pose) == pytest.approx(1.0 / math.sin(math.radians(30)), abs=1e-9)


def test_lidar_beam_sees_a_box_edge_the_axis_misses():
    # the box's left edge 2 mm right of the axis at 2 m: the axis misses, a 0.5 degree beam
    # (radius 8.7 mm at 2 m) does not
    box = Box((3.2, -0.302, 0.0), (0.4, 0.6, 2.0), GREY)
    world = world_with(box)
    pose = Pose(1.0, 0.0, 1.0)
    assert lidar_distance(world, pose) == pytest.approx(9.0)
    assert lidar_distance(world, pose, beam_deg=0.5) == pytest.approx(2.0, abs=1e-3)


@pytest.mark.parametrize("angle_deg", [5.0, 17.3, 30.5])
def test_a_box_edge_at_a_known_angle_lands_on_the_expected_column(angle_deg):
    distance = 3.0
    edge_y = -distance * math.tan(math.radians(angle_deg))  # right of the axis
    # the box spans the axis, so neither of its side faces can be seen: the edge is the front
    # face's, exactly at the angle
    box = Box((1.0 + distance + 0.2, (edge_y + 4.0) / 2, 0.0), (0.4, 4.0 - edge_y, 3.0), GREY)
    r = render(world_with(box), Pose(1.0, 0.0, 1.0))
    expected_u = CAM.cx + CAM.fx * math.tan(math.radians(angle_deg))
    row = r.labels[180]
    last_box_column = int(np.nonzero(row == 0)[0].max())
    assert np.all(row[:last_box_column + 1] == 0)
    assert last_box_column == math.floor(expected_u)


def test_silhouette_pixels_integrate_the_covered_area():
    black = Surface.uniform((0, 0, 0))
    room = Room(size=(10.0, 9.8, 4.0), floor=black, ceiling=black, wall_front=black, wall_back=black,
                wall_left=black, wall_right=black)
    distance = 3.0
    edge_u = 300.25  # pixel 300 spans 299.5 to 300.5: the box, right of the edge, covers 1/4 of it
    edge_y = -(edge_u - CAM.cx) / CAM.fx * distance  # left of the axis; the box spans the axis
    box = Box((1.0 + distance + 0.2, edge_y - 2.0, 0.0), (0.4, 4.0, 3.0), Surface.uniform((200, 200, 200)))
    world = World(room=room, boxes=(box,))
    r = render(world, Pose(1.0, 0.0, 1.0), Camera(psf_sigma_px=0.0))
    full = float(r.image[180, 320, 1])
    assert full == pytest.approx(200 * world.faces.shade[6], abs=1)  # the box's front face
    assert r.labels[180, 300] == -1 and r.labels[180, 301] == 0  # truth: at the pixel centre
    assert float(r.image[180, 300, 1]) == pytest.approx(0.25 * full, abs=2)
    assert float(r.image[180, 301, 1]) == full
    assert r.image[180, 299, 1] == 0


def test_pixel_column_of_a_point_matches_camera_project():
    box = Box((4.0, 0.7, 0.3), (0.3, 0.3, 0.3), GREY)
    world = world_with(box)
    for pose in (Pose(1.0, 0.3, 1.0, 8.0, 4.0, 0.0), Pose(1.5, 0.2, 0.8, -3.0, -5.0, 12.0)):
        uv, depth = CAM.project(box.centre[None, :] - np.array([0.15, 0.0, 0.0]), pose)
        u, v = np.round(uv[0]).astype(int)
        r = render(world, pose)
        assert r.labels[v, u] == 0
        assert r.depth[v, u] == pytest.approx(depth[0], abs=2e-3)


def test_yaw_turns_left_and_pitch_raises_the_nose():
    # a small box 3 m ahead, its front face centred at the camera's height
    world = world_with(Box((4.2, 0.0, 0.9), (0.4, 0.2, 0.2), GREY))

    def box_centre(r):
        rows, cols = np.nonzero(r.labels == 0)
        return cols.mean(), rows.mean()

    u0, v0 = box_centre(render(world, Pose(1.0, 0.0, 1.0)))
    assert (u0, v0) == (pytest.approx(CAM.cx, abs=0.01), pytest.approx(CAM.cy, abs=0.01))
    u1, v1 = box_centre(render(world, Pose(1.0, 0.0, 1.0, yaw_deg=10.0)))
    # turning left moves the box right in the image; its side face shows, so allow a pixel
    assert u1 - u0 == pytest.approx(CAM.fx * math.tan(math.radians(10.0)), abs=1.5)
    assert v1 == pytest.approx(v0, abs=0.6)
    u2, v2 = box_centre(render(world, Pose(1.0, 0.0, 1.0, pitch_deg=10.0)))
    # raising the nose moves it down, and no other face shows
    assert v2 - v0 == pytest.approx(CAM.fy * math.tan(math.radians(10.0)), abs=0.6)
    assert u2 == pytest.approx(u0, abs=0.01)


def test_roll_right_rotates_the_image_counter_clockwise():
    # a tall thin pole ahead: rolling right (right side down) makes its top lean to the left
    pole = Box((4.0, 0.0, 0.0), (0.05, 0.05, 4.0), GREY)
    r = render(world_with(pole), Pose(1.0, 0.0, 1.0, roll_deg=10.0))
    top = np.nonzero(r.labels[20] == 0)[0].mean()
    bottom = np.nonzero(r.labels[340] == 0)[0].mean()
    assert top < bottom


def test_texture_features_expand_with_inverse_distance(tmp_path):
    tex = Surface.texture(stripes_texture(tmp_path), texel_m=0.002)  # stripes 0.256 m apart
    far = render(world_with(front_box(4.0, width=2.0, surface=tex)), Pose(1.0, 0.0, 1.0))
    near = render(world_with(front_box(2.0, width=2.0, surface=tex)), Pose(1.0, 0.0, 1.0))

    def separation(r, distance):
        darkness = 255.0 - r.image[180, :, 1].astype(float)
        start = int(np.argmax(r.labels[180] == 0))  # the face's left edge: the tile's left edge
        tile = slice(start, start + round(0.512 * CAM.fx / distance))  # one tile of the picture
        d, c = darkness[tile], np.arange(640)[tile]
        mid = c[len(c) // 2]
        left = (d * c)[c < mid].sum() / d[c < mid].sum()
        right = (d * c)[c >= mid].sum() / d[c >= mid].sum()
        return right - left

    s_far, s_near = separation(far, 4.0), separation(near, 2.0)
    # the stripes sit 0.256 m apart on the left half of the 2 m wide face (one 0.512 m tile)
    assert s_far == pytest.approx(0.256 * CAM.fx / 4.0, abs=1.0)
    assert abs(s_near - 2.0 * s_far) < 1.0


def test_texture_is_not_mirrored_and_starts_at_the_top_left(tmp_path):
    img = np.full((100, 100, 3), 255, np.uint8)
    img[:20, :20] = 0  # a black square in the top-left corner of the picture
    path = tmp_path / "corner.png"
    cv2.imwrite(str(path), img)
    box = front_box(2.0, width=0.5, height=1.5, surface=Surface.texture(str(path), texel_m=0.005))
    r = render(world_with(box), Pose(1.0, 0.0, 1.0))
    rows, cols = np.nonzero(r.labels == 0)
    top, left = rows.min(), cols.min()
    assert r.image[top + 5, left + 5].max() < 60        # black: the top-left corner of the picture
    assert r.image[top + 5, cols.max() - 5].min() > 100  # the top-right corner is white


def test_mip_mapping_averages_far_fine_texture_instead_of_aliasing(tmp_path):
    img = np.zeros((256, 256, 3), np.uint8)
    img[:, ::2] = 255  # one-texel stripes: far finer than a pixel at 8 m with 1 mm texels
    path = tmp_path / "fine.png"
    cv2.imwrite(str(path), img)
    room = plain_room(wall_front=Surface.texture(str(path), texel_m=0.001))
    cam = Camera(psf_sigma_px=0.0)
    world = World(room=room)
    r = render(world, Pose(1.0, 0.0, 2.0), cam)
    wall = r.image[150:210, 100:540, 1].astype(float)
    assert wall.mean() == pytest.approx(127.5 * world.faces.shade[1], abs=3)  # the average grey
    assert wall.std() < 4.0  # no aliasing pattern


def test_light_scales_and_noise_has_the_requested_sigma():
    world = world_with(front_box(2.0))
    pose = Pose(1.0, 0.0, 1.0)
    base = render(world, pose).image.astype(float)
    dim = render(world, pose, light=0.5).image.astype(float)
    assert dim.mean() == pytest.approx(base.mean() / 2, rel=0.02)
    noisy = render(world, pose, noise_sigma=5.0, rng=np.random.default_rng(1)).image.astype(float)
    assert (noisy - base).std() == pytest.approx(5.0, rel=0.1)
    again = render(world, pose, noise_sigma=5.0, rng=np.random.default_rng(1)).image
    assert np.array_equal(again, noisy.astype(np.uint8))


def test_uniform_box_faces_are_shaded_differently():
    box = Box((3.0, 0.5, 0.0), (0.5, 0.5, 0.8), Surface.uniform((200, 200, 200)))
    r = render(world_with(box), Pose(1.0, 0.0, 1.5, pitch_deg=-15.0))
    values = {tuple(r.image[v, u]) for v, u in zip(*np.nonzero(r.labels == 0))}
    assert len({v[1] for v in values}) >= 3  # front, top and right faces at least


def test_yawed_box_equals_the_rotated_axis_aligned_box():
    a = Box((4.0, 0.0, 0.0), (0.4, 1.0, 1.0), GREY)
    b = Box((4.0, 0.0, 0.0), (1.0, 0.4, 1.0), GREY, yaw_deg=90.0)
    ra = render(world_with(a), Pose(1.0, 0.3, 1.2))
    rb = render(world_with(b), Pose(1.0, 0.3, 1.2))
    assert np.count_nonzero(ra.labels != rb.labels) <= 10  # only rounding at silhouette pixels
    assert np.allclose(ra.depth, rb.depth, atol=1e-3)


def test_nearest_of_overlapping_boxes_wins():
    near = front_box(2.0, width=0.4, height=1.2)
    far = front_box(3.0, width=2.0, height=2.0)
    r = render(world_with(far, near), Pose(1.0, 0.0, 1.0))
    assert r.labels[180, 320] == 1 and r.depth[180, 320] == pytest.approx(2.0, abs=1e-3)
    assert r.labels[180, 200] == 0 and r.depth[180, 200] == pytest.approx(3.0, abs=1e-3)


def test_many_boxes_keep_their_labels():
    # 30 small boxes in a row across the view: face ids beyond the int8 range
    boxes = [Box((4.0, 1.45 - 0.1 * i, 0.9), (0.2, 0.05, 0.2), GREY) for i in range(30)]
    world = world_with(*boxes)
    r = render(world, Pose(1.0, 0.0, 1.0))
    for i in (0, 14, 29):
        u, v = np.round(CAM.project([boxes[i].centre - [0.1, 0.0, 0.0]], Pose(1.0, 0.0, 1.0))[0][0]).astype(int)
        assert r.labels[v, u] == i


def test_inside_a_box_or_outside_the_room_reads_zero():
    box = front_box(2.0)
    world = world_with(box)
    inside = Pose(float(box.centre[0]), 0.0, 1.0)
    assert lidar_distance(world, inside) == 0.0
    r = render(world, inside)
    assert np.all(r.depth == 0) and np.all(r.image == 0)
    assert lidar_distance(world, Pose(-1.0, 0.0, 1.0)) == 0.0


def test_bad_arguments_name_the_parameter():
    world = world_with()
    with pytest.raises(ValueError, match="pose"):
        render(world, (1, 0, 1))
    with pytest.raises(ValueError, match="light"):
        render(world, Pose(1, 0, 1), light=-1)
    with pytest.raises(ValueError, match="noise_sigma"):
        render(world, Pose(1, 0, 1), noise_sigma=-1)
    with pytest.raises(ValueError, match="Pose.x"):
        Pose(float("nan"), 0, 0)
    with pytest.raises(ValueError, match="Camera.width"):
        Camera(width=0)
    with pytest.raises(ValueError, match="box.size"):
        Box((1, 0, 0), (0.5, -1, 1))
    with pytest.raises(ValueError, match="surface.image"):
        Surface.texture("no-such-picture")
    with pytest.raises(ValueError, match="beam_deg"):
        lidar_distance(world, Pose(1, 0, 1), beam_deg=-1)


def test_lidar_on_floats_equals_the_ray_caster_on_rotated_boxes_and_odd_poses():
    from hilrig.world import ray_distances
    from hilrig.world.renderer import beam_directions

    world = world_with(Box((3.0, 0.3, 0.0), (0.5, 1.0, 1.2), GREY, yaw_deg=30.0),
                       Box((5.0, -0.5, 0.5), (0.4, 0.4, 2.0), GREY, yaw_deg=-75.0), front_box(6.0))
    rng = np.random.default_rng(3)
    poses = [Pose(3.0, 0.3, 0.5), Pose(-1.0, 0.0, 1.0), Pose(1.0, 0.0, 1.0, 0.0, 0.0, 0.0),
             Pose(1.0, 0.0, 1.0, 90.0, 90.0, 0.0)]  # inside a box, outside the room, on an axis, straight up
    poses += [Pose(rng.uniform(0.3, 9.7), rng.uniform(-4.5, 4.5), rng.uniform(0.1, 3.9), rng.uniform(-180, 180),
                   rng.uniform(-30, 30), rng.uniform(-30, 30)) for _ in range(300)]
    for pose in poses:
        for beam in (0.0, 0.5):
            t, _ = ray_distances(world, pose.position, beam_directions(pose, beam))
            assert lidar_distance(world, pose, beam_deg=beam) == float(t.min()), (pose, beam)
