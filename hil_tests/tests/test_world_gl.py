"""The OpenGL renderer against the reference ray caster, and the camera's flaws, on small scenes."""

import cv2
import numpy as np
import pytest
from skimage.metrics import structural_similarity

from hilrig.world import (AutoExposure, Box, Camera, CameraFlaws, Motion, Pose, Room, Surface, World,
                          approach_frames, catalogue, load_scenario, raycast, render)
from hilrig.world import glrender
from hilrig.world.flaws import vignette_map

GREY = Surface.uniform((128, 128, 128))
# the flaws one at a time: everything else off
NONE = dict(k1=0.0, k2=0.0, p1=0.0, p2=0.0, vignette_k2=0.0, vignette_k4=0.0, exposure_s=0.0, readout_s=0.0,
            read_noise_dn=0.0, shot_noise_dn=0.0)


def only(**flaws):
    return Camera(psf_sigma_px=0.0, flaws=CameraFlaws(**{**NONE, **flaws}))


def silhouette(labels: np.ndarray) -> np.ndarray:
    """Pixels with a different label in their 3x3 neighbourhood."""
    lab = labels.astype(np.int32)
    edge = np.zeros(lab.shape, bool)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            edge |= np.roll(np.roll(lab, dy, 0), dx, 1) != lab
    return edge


def test_gl_equals_the_ray_caster_on_the_catalogue():
    # one pose per scene, 1.5 m before the frontal box (the frames the vision sees)
    for name, sc in catalogue().items():
        pose = Pose(sc.frontal_box.footprint()[0] - 1.5, sc.start.y + 0.05, sc.start.z, 2.0, 1.0, -1.0)
        gl, ref = render(sc.world, pose), raycast(sc.world, pose)
        edge = silhouette(ref.labels)
        assert np.array_equal(gl.labels[~edge], ref.labels[~edge]), name
        assert np.abs(gl.depth[~edge] - ref.depth[~edge]).max() < 1e-3, name
        assert np.count_nonzero(gl.labels != ref.labels) < 0.01 * gl.labels.size, name
        assert structural_similarity(gl.image, ref.image, channel_axis=2) > 0.95, name


def test_one_renderer_process_is_reused_and_worlds_are_sent_once():
    world = World(boxes=(Box((4.0, 0.0, 0.0), (0.4, 1.0, 1.0), GREY),))
    a = glrender.renderer()
    render(world, Pose(1.0, 0.0, 1.0))
    render(world, Pose(1.2, 0.0, 1.0))
    assert glrender.renderer() is a and a._sent[id(world)] is world and a._process.poll() is None


def test_missing_egl_is_one_clear_error(monkeypatch):
    import moderngl

    def no_egl(**kw):
        raise Exception("libEGL.so.1: cannot open shared object file")

    monkeypatch.setattr(moderngl, "create_standalone_context", no_egl)
    with pytest.raises(glrender.GLUnavailableError, match="no headless OpenGL .EGL. context: libEGL") as exc:
        glrender.GLServer()
    assert "\n" not in str(exc.value) and isinstance(exc.value, OSError)
    # the same failure in the renderer process reaches the caller as the same one line
    with pytest.raises(glrender.GLUnavailableError, match="no headless OpenGL .EGL. context") as exc:
        glrender.GLRenderer(backend="no-such-backend")
    assert "\n" not in str(exc.value)


def test_distortion_moves_a_point_where_opencv_projects_it():
    cam = only(k1=-0.5, k2=0.25, p1=0.001, p2=0.001)
    box = Box((4.0, 1.1, 1.3), (0.1, 0.1, 0.1), GREY)  # up and to the left, far off the axis
    world = World(boxes=(box,))
    pose = Pose(1.0, 0.0, 1.0)
    r = render(world, pose, cam)
    face_centre = box.centre - [0.05, 0.0, 0.0]
    body = (face_centre - pose.position) @ pose.rotation()
    obj = np.array([[-body[1], -body[2], body[0]]])  # OpenCV's camera frame: x right, y down, z ahead
    uv, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), cam.K, cam.flaws.coefficients)
    u, v = np.round(uv.reshape(2)).astype(int)
    assert r.labels[v, u] == 0
    pinhole_u, pinhole_v = np.round(cam.project([face_centre], pose)[0][0]).astype(int)
    assert r.labels[pinhole_v, pinhole_u] == -1  # barrel distortion pulled it towards the centre
    assert r.depth[v, u] == pytest.approx(body[0], abs=1e-3)


def test_vignetting_darkens_the_corners_as_its_map_says():
    white = Surface.uniform((200, 200, 200))
    room = Room(size=(10.0, 9.8, 4.0), wall_front=white)
    cam = only(vignette_k2=-0.3, vignette_k4=0.05)
    r = render(World(room=room), Pose(9.0, 0.0, 2.0), cam)  # 1 m before the front wall: it fills the view
    centre, corner = float(r.image[180, 320, 1]), float(r.image[5, 5, 1])
    assert corner / centre == pytest.approx(float(vignette_map(cam)[5, 5, 0]), abs=0.02)
    assert corner < 0.9 * centre


def edge_columns(image, row):
    """Columns where the green channel crosses half way between its extremes in ``row``."""
    g = image[row, :, 1].astype(float)
    mid = (g.min() + g.max()) / 2
    return np.nonzero(np.diff(np.sign(g - mid)))[0]


def test_rolling_shutter_slants_a_vertical_edge_by_the_yaw_during_readout():
    black, white = Surface.uniform((0, 0, 0)), Surface.uniform((250, 250, 250))
    room = Room(size=(10.0, 9.8, 4.0), wall_front=black, floor=black, ceiling=black, wall_left=black,
                wall_right=black)
    world = World(room=room, boxes=(Box((5.2, -1.0, 0.0), (0.4, 2.0, 4.0), white),))  # its left edge at y = 0
    cam = only(readout_s=0.025, shutter_bands=36)
    still = render(world, Pose(1.0, 0.0, 2.0), cam)
    moving = render(world, Pose(1.0, 0.0, 2.0), cam, motion=Motion(yaw_rate_deg_s=100.0))
    top, bottom = edge_columns(moving.image, 10)[0], edge_columns(moving.image, 349)[0]
    assert edge_columns(still.image, 10)[0] == edge_columns(still.image, 349)[0]
    # yawing left moves the scene right in the image; the bottom rows are read 0.025 * 339 / 359 s later
    expected = cam.fx * np.tan(np.radians(100.0 * 0.025 * 339 / 359))
    assert bottom - top == pytest.approx(expected, abs=2.5)


def test_motion_blur_spreads_an_edge_over_the_distance_moved_in_the_exposure():
    black, white = Surface.uniform((0, 0, 0)), Surface.uniform((250, 250, 250))
    room = Room(size=(10.0, 9.8, 4.0), wall_front=black, floor=black, ceiling=black, wall_left=black,
                wall_right=black)
    world = World(room=room, boxes=(Box((3.2, -1.0, 0.0), (0.4, 2.0, 4.0), white),))  # 2 m ahead
    cam = only(exposure_s=0.02, blur_subframes=8)
    still = render(world, Pose(1.0, 0.0, 2.0), cam).image[180, :, 1].astype(float)
    moving = render(world, Pose(1.0, 0.0, 2.0), cam, motion=Motion(vy=2.0)).image[180, :, 1].astype(float)
    ramp = lambda g: np.count_nonzero((g > 0.05 * g.max()) & (g < 0.95 * g.max()))  # noqa: E731
    spread = cam.fx * 2.0 * 0.02 / 2.0  # 0.04 m sideways at 2 m: 10.6 px
    assert ramp(still) <= 2
    assert ramp(moving) == pytest.approx(spread, abs=2.5)


def test_auto_exposure_steps_towards_its_target_between_frames():
    world = World(room=Room(size=(10.0, 9.8, 4.0)))
    cam = only()
    ae = AutoExposure()
    means, gains = [], []
    for _ in range(6):
        r = render(world, Pose(2.0, 0.0, 1.5), cam, light=0.5, exposure=ae)
        means.append(float(r.image.mean()))
        gains.append(r.gain)
    assert gains[0] == 1.0 and all(b == pytest.approx(a * cam.flaws.ae_step) for a, b in zip(gains, gains[1:4]))
    assert means[1] > means[0] * 1.08  # one visible step a frame
    settled = AutoExposure()
    settled.settle(means[0], cam.flaws)
    assert abs(means[0] * settled.gain - cam.flaws.ae_target) <= cam.flaws.ae_tolerance * cam.flaws.ae_target


def test_sensor_noise_grows_with_the_signal():
    cam = only(read_noise_dn=1.0, shot_noise_dn=0.25)
    sigmas = []
    for grey in (40, 200):
        wall = Surface.uniform((grey, grey, grey))
        room = Room(size=(10.0, 9.8, 4.0), wall_front=wall)
        r = render(World(room=room), Pose(9.0, 0.0, 2.0), cam, rng=np.random.default_rng(3))
        patch = r.image[150:210, 280:360, 1].astype(float)
        shade = World(room=room).faces.shade[1]
        sigmas.append((patch.std(), np.sqrt(1.0 + 0.25 * grey * shade)))
    for measured, expected in sigmas:
        assert measured == pytest.approx(expected, rel=0.12)


def test_degraded_approach_frames_keep_the_triggers_and_differ_from_the_clean_ones():
    sc = load_scenario("side-1-left-d60")
    clean = approach_frames(sc, (150, 120), rng=np.random.default_rng(5))
    bad = approach_frames(sc, (150, 120), rng=np.random.default_rng(5), degraded=True)
    again = approach_frames(sc, (150, 120), rng=np.random.default_rng(5), degraded=True)
    for c, b, a in zip(clean, bad, again):
        assert b.lidar_m == pytest.approx(c.lidar_m) and b.pose == c.pose
        assert b.camera.flaws is not None and c.camera.flaws is None
        assert np.array_equal(a.image, b.image)
        assert structural_similarity(b.image, c.image, channel_axis=2) < 0.8
        assert np.all(b.labels[b.depth > 0] >= -1)


def test_bad_flaws_and_arguments_name_the_parameter():
    world = World()
    with pytest.raises(ValueError, match="CameraFlaws.exposure_s"):
        CameraFlaws(exposure_s=-1.0)
    with pytest.raises(ValueError, match="CameraFlaws.blur_subframes"):
        CameraFlaws(blur_subframes=0)
    with pytest.raises(ValueError, match="Camera.flaws"):
        Camera(flaws="ardrone")
    with pytest.raises(ValueError, match="motion"):
        render(world, Pose(1, 0, 1), motion=(1, 0, 0))
    with pytest.raises(ValueError, match="exposure"):
        render(world, Pose(1, 0, 1), exposure=1.0)
    with pytest.raises(ValueError, match="Motion.vx"):
        Motion(vx=float("nan"))
    with pytest.raises(ValueError, match="degraded"):
        approach_frames("side-1-left-d60", degraded="yes")



def test_timing_command_sets_the_gl_renderer_beside_the_ray_caster(capsys):
    from hilrig.world import cli

    assert cli.main(["timing", "frontal-1", "--frames", "1"]) == 0
    out = capsys.readouterr().out
    assert "GL, simulated drone" in out and "ray caster (old)" in out and "degraded camera" in out
    assert cli.main(["timing", "--frames", "0"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("hilrig.world timing: error: --frames") and err.count("\n") == 1


def test_a_dead_renderer_process_is_one_error_then_replaced():
    world = World()
    render(world, Pose(1.0, 0.0, 1.0))
    gl = glrender.renderer()
    gl._process.kill()
    gl._process.wait()
    with pytest.raises(glrender.GLUnavailableError, match="renderer process") as exc:
        render(world, Pose(1.0, 0.0, 1.0))
    assert "\n" not in str(exc.value)
    assert render(world, Pose(1.0, 0.0, 1.0)).image.shape == (360, 640, 3)
    assert glrender.renderer() is not gl


def test_one_exposure_of_the_whole_view_draws_what_the_band_by_band_path_draws():
    # the fast path (no depth pre-pass, no blending, no discard) against the rolling-shutter
    # path with two bands of the same pose, both with 4x MSAA and without
    from hilrig.world.flaws import SourceView
    from hilrig.world.renderer import _bands

    sc = load_scenario("side-1-left-d60")
    camera = Camera(psf_sigma_px=0.0)
    view = SourceView(camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy)
    ((_, _, clips, clip, axis, axes),) = _bands(sc.start, camera, view, None, sc.world.room.size)
    halves = [(0, 180, clips, clip, axis, axes), (180, 360, clips, clip, axis, axes)]
    gl = glrender.renderer()
    for msaa in (True, False):
        whole, depth, labels = gl.draw(sc.world, view, [(0, 360, clips, clip, axis, axes)], 1.0, msaa=msaa)
        banded, depth_b, labels_b = gl.draw(sc.world, view, halves, 1.0, msaa=msaa)
        differ = np.abs(whole.astype(int) - banded.astype(int)).max(axis=2) > 1
        assert np.count_nonzero(differ) < 20, msaa
        assert np.array_equal(labels, labels_b) and np.array_equal(depth, depth_b)
