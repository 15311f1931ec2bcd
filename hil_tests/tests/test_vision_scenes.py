"""The vision on rendered scenes of the catalogue (hilrig.world): the fused method (default),
the paper's where named, and mirrored scenes giving mirrored decisions.

Single randomised approaches are noisy (a dim frame, a drifting pose), so the side-obstacle cases
are asserted on rates over a fixed set of approaches; the seeds are fixed, so a run is
reproducible and a regression shows as a lower rate. Each assertion would fail for a method that
picks sides at random or always the same side.
"""

import numpy as np
import pytest

from groundstation.vision import OBSTACLE, analyze, calibrate_template, measure_distance_ratio
from hilrig.world import Box, Pose, Room, Surface, World, approach_frames, catalogue, render

DANGER_M = 2.7
TRIALS = 2  # randomised approaches per scenario, besides the exact one


@pytest.fixture(scope="module")
def cat():
    return catalogue()


def approaches(scenario, index):
    """The exact approach, then TRIALS randomised ones with fixed seeds."""
    yield approach_frames(scenario)
    for t in range(TRIALS):
        yield approach_frames(scenario, rng=np.random.default_rng(9000 + 100 * index + t))


def target_is_clear(decision, frame) -> bool:
    """The target pixel of frame 3 is not on a box within the danger zone."""
    x, y = (int(round(v)) for v in decision.target_px)
    h, w = frame.labels.shape
    x, y = min(max(x, 0), w - 1), min(max(y, 0), h - 1)
    return not (frame.labels[y, x] >= 0 and 0 < frame.depth[y, x] <= DANGER_M)


@pytest.mark.parametrize("name", ["frontal-1", "frontal-2", "frontal-3", "frontal-4"])
def test_frontal_obstacle_gets_a_free_side_and_a_clear_target(cat, name):
    # frontal-3 is poor texture and frontal-4 texture-less: the free region decides.
    scenario = cat[name]
    results = []
    for frames in approaches(scenario, list(cat).index(name)):
        d = analyze(*[f.image for f in frames])
        results.append(d.side in scenario.free_sides and target_is_clear(d, frames[2]))
        # The bearing points to the chosen side (positive = left).
        if d.side != "none":
            assert (d.bearing_deg > 0) == (d.side == "left")
    assert sum(results) >= len(results) - 1, results
    assert results[0], "the exact (noise-free) approach must succeed"


def test_aligned_side_obstacle_preferred_side_rate(cat):
    names = [n for n in cat if n.startswith("side-") and n.endswith("-d0")]
    assert len(names) == 6
    hits, total, blocked = 0, 0, []
    chosen = set()
    for name in names:
        scenario = cat[name]
        for k, frames in enumerate(approaches(scenario, list(cat).index(name))):
            d = analyze(*[f.image for f in frames])
            total += 1
            hits += d.side == scenario.preferred_side
            if d.side not in scenario.free_sides and d.side != "none":
                blocked.append((name, k, d.side))
            chosen.add(d.side)
    # Never the side the side obstacle blocks (hovering is allowed: on the exact approach of the
    # right-hand cases the fixed box at the left edge of the frame is featureless, so unknown).
    assert not blocked, blocked
    # Preferred sides are balanced (3 left, 3 right): always-left or random would fail.
    assert {"left", "right"} <= chosen
    assert hits / total >= 0.75, f"preferred side in {hits}/{total} approaches"


def test_obstacle_points_match_the_ground_truth(cat):
    frames = approach_frames(cat["side-1-left-d0"])
    d = analyze(*[f.image for f in frames], method="paper")
    h, w = frames[2].labels.shape
    xi = np.clip(np.round(d.points[:, 0]).astype(int), 0, w - 1)
    yi = np.clip(np.round(d.points[:, 1]).astype(int), 0, h - 1)
    truth = (frames[2].labels[yi, xi] >= 0) & (frames[2].depth[yi, xi] <= DANGER_M)
    pred = d.labels == OBSTACLE
    precision = (truth & pred).sum() / max(1, pred.sum())
    recall = (truth & pred).sum() / max(1, truth.sum())
    assert truth.sum() >= 20 and (~truth).sum() >= 10
    assert precision >= 0.85 and recall >= 0.7, (precision, recall)


def test_rendered_distance_ratio_follows_the_pinhole_template():
    board = Box((6.0, 0.0, 0.0), (0.1, 6.0, 3.5), Surface.texture("astronaut", 0.0025))
    world = World(Room(), (board,))
    face = board.position[0] - board.size[0] / 2
    measured = {15: [], 30: []}
    for z_cm in (150, 300):
        z = z_cm / 100
        f0 = render(world, Pose(face - z, 0.0, 1.2))
        for s in (15, 30):
            fs = render(world, Pose(face - z + s / 100, 0.0, 1.2))
            r = measure_distance_ratio(f0.image, fs.image, mask=fs.labels == 0)
            assert r == pytest.approx(z_cm / (z_cm - s), abs=0.01)
            measured[s].append((z_cm, r))
    t = calibrate_template(measured)
    assert t.reference(15) == pytest.approx(300 / 285, abs=0.01)
    assert t.reference(30) == pytest.approx(300 / 270, abs=0.01)


MIRROR = {"left": "right", "right": "left", "none": "none"}


@pytest.mark.parametrize("method, name", [(m, n) for m in ("free-space", "fused") for n in
                                          ("side-1-left-d60", "side-4-right-d0", "side-3-left-d120", "frontal-2")])
def test_mirrored_scene_gives_the_mirrored_decision(cat, method, name):
    # frontal-2 has both sides free: the fused method breaks the tie by the geometry (the drone's
    # offset from the obstacle), which mirrors with the scene, not by the paper's point counts.
    # The frames flipped left to right are the mirrored scenario (its preferred and free sides
    # swapped): the decision must be the mirror image, side and sidestep.
    scenario = cat[name]
    frames = approach_frames(scenario, rng=np.random.default_rng(4242))
    images = [f.image for f in frames]
    lidar = [100 * f.lidar_m for f in frames]
    d = analyze(*images, lidar_cm=lidar, method=method)
    m = analyze(*[np.ascontiguousarray(im[:, ::-1]) for im in images], lidar_cm=lidar, method=method)
    assert m.side == MIRROR[d.side], (d.reason, m.reason)
    assert d.side in scenario.free_sides
    assert m.side in tuple(MIRROR[s] for s in scenario.free_sides)
    if scenario.preferred_side:
        assert d.side == scenario.preferred_side and m.side == MIRROR[scenario.preferred_side]
    # The paper's target (densest free cluster) is not mirror-exact, only its side: signs below.
    assert (m.bearing_deg > 0) == (m.side == "left")
    # The fused method (default) has the free-space offset when free space shows its side free.
    assert (d.lateral_offset_m is None) == (m.lateral_offset_m is None)
    if d.lateral_offset_m is not None:
        assert m.lateral_offset_m == pytest.approx(-d.lateral_offset_m, abs=0.15)
        assert (d.lateral_offset_m > 0) == (d.side == "left")
    assert (d.bearing_deg > 0) == (d.side == "left")


@pytest.mark.parametrize("index, name", list(enumerate(catalogue())))
def test_every_catalogue_scene_mirrored_gives_the_mirrored_decision(cat, index, name):
    # The fused method (default) is mirror-exact by construction (vision.symmetric): for every
    # scene of the catalogue, the frames flipped left to right give exactly the mirrored side,
    # bearing and sidestep, whatever the scene (one jittered approach each, to keep it lean).
    frames = approach_frames(cat[name], rng=np.random.default_rng(900 + index))
    images = [f.image for f in frames]
    lidar = [100 * f.lidar_m for f in frames]
    d = analyze(*images, lidar_cm=lidar)
    m = analyze(*[np.ascontiguousarray(im[:, ::-1]) for im in images], lidar_cm=lidar)
    assert m.side == MIRROR[d.side], (d.reason, m.reason)
    for got, want in ((m.bearing_deg, d.bearing_deg), (m.lateral_offset_m, d.lateral_offset_m)):
        assert (got is None) == (want is None)
        if want is not None:
            assert got == -want


def test_degraded_frames_mirrored_with_the_mirrored_lens_give_the_mirrored_decision(cat):
    # Flipped frames of a real camera are the pictures of its mirror image: the lens model mirrors
    # too (vision.symmetric.mirror_camera); then the decision is exactly mirrored.
    from groundstation.vision.camera import CameraModel
    from groundstation.vision.symmetric import mirror_camera
    from hilrig.world import Camera
    from hilrig.world.flaws import CameraFlaws

    c, fl = Camera(), CameraFlaws()
    camera = CameraModel(c.width, c.height, c.fx, c.fy, c.cx, c.cy, (fl.k1, fl.k2, fl.p1, fl.p2, 0.0), "rig")
    for name in ("side-3-right-d60", "frontal-3"):
        frames = approach_frames(cat[name], rng=np.random.default_rng(31), degraded=True)
        images = [f.image for f in frames]
        d = analyze(*images, camera=camera)
        m = analyze(*[np.ascontiguousarray(im[:, ::-1]) for im in images], camera=mirror_camera(camera))
        assert m.side == MIRROR[d.side], (name, d.reason, m.reason)
        assert (m.bearing_deg is None) == (d.bearing_deg is None)
        if d.bearing_deg is not None:
            assert m.bearing_deg == -d.bearing_deg


def test_degraded_camera_side_obstacle_scene_is_avoided_on_the_free_side(cat):
    # The AR.Drone 2.0 camera's flaws (hilrig.world's degraded rendering), undistorted with the
    # same lens model a calibration would give.
    from groundstation.vision.camera import CameraModel
    from hilrig.world import Camera
    from hilrig.world.flaws import CameraFlaws

    c, fl = Camera(), CameraFlaws()
    camera = CameraModel(c.width, c.height, c.fx, c.fy, c.cx, c.cy, (fl.k1, fl.k2, fl.p1, fl.p2, 0.0), "rig")
    scenario = cat["side-1-right-d60"]
    frames = approach_frames(scenario, rng=np.random.default_rng(77), degraded=True)
    d = analyze(*[f.image for f in frames], camera=camera, method="free-space")
    assert d.side in ("left", "none")  # never the blocked right
    assert d.side == "left", d.reason
    assert 0.4 < d.lateral_offset_m < 1.3
    fused = analyze(*[f.image for f in frames], camera=camera)
    assert fused.method == "fused" and fused.side == "left", fused.reason
