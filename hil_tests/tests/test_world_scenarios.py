"""Scenario files, the paper's catalogue, the approach frames, the command line."""

import copy
import json

import cv2
import numpy as np
import pytest

from hilrig.world import (Jitter, Pose, Scenario, approach_frames, catalogue, lidar_distance, load_scenario,
                          parse_scenario, passable_sides, render)
from hilrig.world import cli
from hilrig.world.paper_cases import dumps, multi_scenarios, paper_scenarios
from hilrig.world.scenario import SCENARIO_DIR, scenario_to_json


@pytest.fixture(scope="module")
def cat():
    return catalogue()


def minimal():
    return {
        "format": 1, "name": "mini", "room": {"size": [10, 9.8, 4], "walls": {"kind": "uniform", "colour": [150, 150, 150]}},
        "boxes": [{"role": "frontal", "position": [5.25, 0, 0], "size": [0.5, 0.8, 1.3],
                   "surface": {"kind": "texture", "image": "astronaut", "texel_m": 0.0025}}],
        "start": {"x": 1, "y": 0, "z": 1}, "goal_x": 9,
    }


def test_the_catalogue_holds_the_papers_cases(cat):
    assert {"frontal-1", "frontal-2", "frontal-3", "frontal-4"} <= set(cat)
    for kind in (1, 3, 4):
        for side in ("left", "right"):
            for d in (0, 60, 120):
                assert f"side-{kind}-{side}-d{d}" in cat
    assert len([n for n in cat if not n.startswith("multi-")]) == 22
    assert {"multi-two-in-line", "multi-three-staggered", "multi-narrow-gap"} <= set(cat)


def test_catalogue_files_are_what_the_generator_writes():
    for name, obj in {**paper_scenarios(), **multi_scenarios()}.items():
        assert (SCENARIO_DIR / f"{name}.json").read_text() == dumps(obj) + "\n", name


def test_catalogue_roles_sides_and_geometry_agree(cat):
    for name, s in cat.items():
        assert isinstance(s, Scenario) and s.name == name
        assert s.roles[s.frontal] == "frontal"
        if name.startswith("multi-"):
            continue
        assert s.free_sides == passable_sides(s.world, s.frontal), name
        fx0, fx1, _, _ = s.frontal_box.footprint()
        assert s.start.x < fx0 < s.goal
        if name.startswith("frontal-"):
            assert s.side is None and s.preferred_side is None and s.free_sides == ("left", "right")
            continue
        side_y = s.side_box.position[1]
        assert s.preferred_side == ("right" if side_y > 0 else "left"), name
        assert s.preferred_side in s.free_sides
        d = round((s.side_box.footprint()[0] - fx0) * 100)
        assert name.endswith(f"-d{d}")
        # beside the frontal obstacle the side one blocks its side unless it stands far enough behind
        blocked_side = "left" if side_y > 0 else "right"
        assert (blocked_side in s.free_sides) == (d == 120), name


def test_every_scenario_renders_with_the_frontal_box_in_the_middle(cat):
    for name, s in cat.items():
        r = render(s.world, s.start)
        assert r.labels[180, 320] == s.frontal, name
        assert np.count_nonzero(r.labels == -1) > 0.3 * r.labels.size  # the room is visible


def test_approach_frames_are_taken_at_the_lidar_distances(cat):
    s = cat["side-1-left-d60"]
    frames = approach_frames(s)
    assert len(frames) == 3
    xs = []
    for f, d in zip(frames, (150, 135, 120)):
        assert abs(lidar_distance(s.world, f.pose) - d / 100) < 0.01
        assert f.lidar_m == pytest.approx(d / 100, abs=1e-4)
        assert f.pose.y == s.start.y and f.pose.z == s.start.z
        assert f.labels[180, 320] == s.frontal
        assert f.depth[180, 320] == pytest.approx(d / 100, abs=1e-3)
        xs.append(f.pose.x)
    assert xs[1] - xs[0] == pytest.approx(0.15, abs=1e-3) and xs[2] - xs[1] == pytest.approx(0.15, abs=1e-3)


def test_randomised_approach_still_reads_the_distances_and_varies(cat):
    s = cat["frontal-3"]
    a = approach_frames(s, rng=np.random.default_rng(7))
    b = approach_frames(s, rng=np.random.default_rng(8))
    again = approach_frames(s, rng=np.random.default_rng(7))
    for f, d in zip(a, (150, 135, 120)):
        assert abs(lidar_distance(s.world, f.pose) - d / 100) < 0.01
        assert f.light != 1.0 and f.noise_sigma > 0
    assert a[0].pose != b[0].pose
    assert all(np.array_equal(x.image, y.image) for x, y in zip(a, again))
    assert len({round(f.pose.yaw_deg, 6) for f in a}) == 3  # the drone wobbles between frames
    none = approach_frames(s, (150,), rng=np.random.default_rng(7), jitter=Jitter.none())
    assert none[0].pose.y == s.start.y and none[0].pose.yaw_deg == 0.0


def test_approach_errors_are_clear(cat):
    s = cat["frontal-1"]
    with pytest.raises(ValueError, match="distances_cm"):
        approach_frames(s, (600,))  # the frontal box is 400 cm from the start: already closer
    with pytest.raises(ValueError, match="distances_cm"):
        approach_frames(s, ("far",))
    with pytest.raises(ValueError, match="jitter"):
        approach_frames(s, rng=np.random.default_rng(0), jitter=0.1)


def test_sift_finds_texture_on_good_boxes_and_little_on_the_textureless_one(cat):
    sift = cv2.SIFT_create()

    def box_keypoints(name):
        frame = approach_frames(cat[name], (135,))[0]
        kps = sift.detect(cv2.cvtColor(frame.image, cv2.COLOR_BGR2GRAY), None)
        return sum(frame.labels[int(k.pt[1]), int(k.pt[0])] == 0 for k in kps)

    good = [box_keypoints("frontal-1"), box_keypoints("frontal-2")]
    poor, none = box_keypoints("frontal-3"), box_keypoints("frontal-4")
    assert min(good) > 60  # 190 and 85 when written
    assert none < 10  # 1 when written: only where its edges meet the background
    assert poor < min(good) / 2


def test_the_example_file_loads_with_consistent_sides(cat):
    s = load_scenario(SCENARIO_DIR / "examples" / "cluttered.json")
    assert s.name not in cat  # examples are not part of the paper's catalogue
    assert s.free_sides == passable_sides(s.world, s.frontal) == ("right",)
    assert s.frontal_box.yaw_deg == 20
    frames = approach_frames(s, (150, 120))
    assert [round(f.lidar_m, 4) for f in frames] == [1.5, 1.2]


def test_approach_must_head_forward(cat):
    s = cat["frontal-1"]
    turned = Scenario(**{**s.__dict__, "start": s.start.moved(yaw_deg=90.0)})
    with pytest.raises(ValueError, match="heading"):
        approach_frames(turned)


def test_box_at_finds_collisions(cat):
    s = cat["side-1-left-d0"]
    front = s.frontal_box
    assert s.world.box_at(front.centre) == s.frontal
    assert s.world.box_at(s.start.position) is None
    just_before = (front.footprint()[0] - 0.2, 0.0, 1.0)
    assert s.world.box_at(just_before) is None
    assert s.world.box_at(just_before, margin=0.25) == s.frontal


def test_load_by_name_and_by_path_agree(cat, tmp_path):
    by_name = load_scenario("frontal-2")
    by_path = load_scenario(SCENARIO_DIR / "frontal-2.json")
    assert by_name.world == by_path.world and by_name.start == by_path.start
    path = tmp_path / "mine.json"
    path.write_text(json.dumps(minimal()))
    s = load_scenario(str(path))
    assert s.name == "mini" and s.free_sides == ("left", "right") and s.side is None
    assert s.goal == 9.0 and s.start == Pose(1.0, 0.0, 1.0)


def _error(obj, tmp_path):
    path = tmp_path / "bad.json"
    path.write_text(obj if isinstance(obj, str) else json.dumps(obj))
    with pytest.raises(ValueError) as info:
        load_scenario(path)
    assert "bad.json" in str(info.value)
    return str(info.value)


def mutate(change):
    obj = copy.deepcopy(minimal())
    change(obj)
    return obj


@pytest.mark.parametrize("change, expected", [
    (lambda o: o.pop("boxes"), "missing 'boxes'"),
    (lambda o: o.update(colour=1), "unknown key 'colour'"),
    (lambda o: o.update(format=3), "format: expected 1 or 2"),
    (lambda o: o.update(format=True), "format: expected 1 or 2"),
    (lambda o: o["boxes"][0].update(role="front"), "boxes[0].role"),
    (lambda o: o["boxes"][0].update(size=[0.5, 0, 1]), "boxes[0].size[1]"),
    (lambda o: o["boxes"][0].update(position=[5, 0]), "boxes[0].position"),
    (lambda o: o["boxes"][0]["surface"].update(image="nebula"), "boxes[0].surface"),
    (lambda o: o["boxes"][0]["surface"].update(kind="shiny"), "boxes[0].surface.kind"),
    (lambda o: o["boxes"][0].update(position=[9.9, 0, 0]), "does not fit in the room"),
    (lambda o: o["boxes"].append(copy.deepcopy(o["boxes"][0])), "exactly one box must have role"),
    (lambda o: o["boxes"][0].update(role="side"), "exactly one box must have role"),
    (lambda o: o["start"].update(x=5.3), "inside box 0"),
    (lambda o: o["start"].update(x=-1), "outside the room"),
    (lambda o: o["start"].pop("z"), "start: missing 'z'"),
    (lambda o: o.update(goal_x=0.5), "goal_x"),
    (lambda o: o.update(goal_x="end"), "goal_x: expected a number"),
    (lambda o: o.update(preferred_side="up"), "preferred_side"),
    (lambda o: o.update(free_sides=["left"], preferred_side="right"), "not among free_sides"),
    (lambda o: o.update(free_sides="left"), "free_sides"),
    (lambda o: o.update(room="no-such-room"), "no room file"),
    (lambda o: o["room"].update(size=[10, -1, 3]), "room.size[1]"),
])
def test_bad_scenarios_name_the_problem(change, expected, tmp_path):
    assert expected in _error(mutate(change), tmp_path)


def minimal2():
    """Format 2: two frontal boxes in line, each with its sides."""
    obj = minimal()
    obj["format"] = 2
    second = copy.deepcopy(obj["boxes"][0])
    second["position"] = [7.25, 0.4, 0]
    second["preferred_side"] = "right"
    obj["boxes"] = [second, obj["boxes"][0]]   # not in flight order: the scenario sorts them by x
    return obj


def test_format_2_holds_several_obstacles_each_with_its_sides():
    s = parse_scenario(minimal2(), source="test")
    assert [o.index for o in s.obstacles] == [1, 0]           # nearest the start first
    assert s.frontal == 1 and s.preferred_side is None and s.free_sides == ("left", "right")
    assert s.obstacles[1].preferred_side == "right"
    assert s.frontal_boxes == (s.world.boxes[1], s.world.boxes[0])
    from hilrig.world.scenario import scenario_to_json

    again = parse_scenario(scenario_to_json(s), source="round trip")
    assert again.obstacles == s.obstacles


def test_format_2_free_sides_default_to_the_geometry():
    obj = minimal2()
    obj["boxes"].append({"role": "side", "position": [5.25, 1.0, 0], "size": [0.5, 0.7, 1.4],
                         "surface": {"kind": "uniform", "colour": [200, 200, 200]}})
    s = parse_scenario(obj, source="test")
    assert s.obstacles[0].free_sides == ("right",)            # the side box blocks the left of the first
    assert s.obstacles[1].free_sides == ("left", "right")


@pytest.mark.parametrize("change, expected", [
    (lambda o: o.update(preferred_side="left"), "unknown key 'preferred_side'"),
    (lambda o: o["boxes"][0].update(preferred_side="up"), "boxes[0].preferred_side"),
    (lambda o: o["boxes"][0].update(free_sides=["left"]), "boxes[0].preferred_side: 'right' is not among"),
    (lambda o: o["boxes"][1].update(role="other", free_sides=["left"]), "belong to a box of role"),
    (lambda o: [(b.update(role="fixed"), b.pop("preferred_side", None)) for b in o["boxes"]],
     "at least one box must have role"),
    (lambda o: o["boxes"][0].update(position=[9.5, 0.4, 0]), "boxes[0]: the frontal box"),
    (lambda o: o["boxes"][0].update(preferred_by="nearest"), "boxes[0].preferred_by: \"nearest\" is not one of"),
    (lambda o: o["boxes"][0].update(preferred_side=None, preferred_by="shorter"),
     "boxes[0].preferred_by: needs the preferred_side"),
    (lambda o: o["boxes"][1].update(role="side", preferred_by="shorter"), "belong to a box of role"),
])
def test_bad_format_2_scenarios_name_the_problem(change, expected, tmp_path):
    obj = minimal2()
    change(obj)
    assert expected in _error(obj, tmp_path)


def test_the_multi_obstacle_cases(cat):
    two = cat["multi-two-in-line"]
    assert len(two.obstacles) == 2 and all(o.free_sides == ("left", "right") for o in two.obstacles)
    assert two.world.room.size[0] - two.goal == pytest.approx(0.7)   # the front wall just past the goal
    gaps = [b.footprint()[0] - a.footprint()[0] for a, b in zip(two.frontal_boxes, two.frontal_boxes[1:])]
    assert gaps == [pytest.approx(3.5)]
    three = cat["multi-three-staggered"]
    assert [o.preferred_side for o in three.obstacles] == [None, "right", "left"]
    assert [o.preferred_by for o in three.obstacles] == [None, "shorter", "shorter"]
    again = parse_scenario(json.loads(json.dumps(scenario_to_json(three))), source="again")
    assert again.obstacles == three.obstacles
    # each staggered box still stands across the take-off line
    for box in three.frontal_boxes:
        _, _, y0, y1 = box.footprint()
        assert y0 < three.start.y < y1
    gap = cat["multi-narrow-gap"]
    assert gap.obstacles[0].free_sides == ()


def test_unreadable_and_invalid_json_files(tmp_path):
    assert "invalid JSON at line 1" in _error("{not json", tmp_path)
    assert "expected an object" in _error("[1, 2]", tmp_path)
    with pytest.raises(ValueError, match="neither a file nor a catalogue name"):
        load_scenario(tmp_path / "missing.json")


def test_user_texture_file_relative_to_the_scenario(tmp_path):
    img = np.zeros((64, 64, 3), np.uint8)
    img[::8] = 255
    cv2.imwrite(str(tmp_path / "stripes.png"), img)
    obj = mutate(lambda o: o["boxes"][0].update(surface={"kind": "texture", "image": "stripes.png", "texel_m": 0.01}))
    s = parse_scenario(obj, source="test", base_dir=tmp_path)
    r = render(s.world, Pose(3.5, 0, 1))
    column = r.image[:, 320, 1][r.labels[:, 320] == 0].astype(float)
    assert column.max() - column.min() > 100  # the stripes are there


def test_cli_list_and_render(tmp_path, capsys):
    assert cli.main(["list"]) == 0
    assert "side-3-right-d120" in capsys.readouterr().out
    out = tmp_path / "f.png"
    assert cli.main(["render", "frontal-4", "--distance", "150", "135", "--out", str(out), "--all"]) == 0
    image = cv2.imread(str(out))
    assert image.shape == (720, 640, 3)
    assert cv2.imread(str(tmp_path / "f_depth.png")).shape == (720, 640, 3)
    assert cv2.imread(str(tmp_path / "f_labels.png")).shape == (720, 640, 3)
    data = np.load(tmp_path / "f.npz")
    assert data["depth"].shape == (2, 360, 640) and data["labels"].dtype == np.int16
    assert cli.main(["render", "frontal-4", "--pose", "3", "0", "1", "--out", str(out)]) == 0
    plan = tmp_path / "plan.png"
    assert cli.main(["render", "side-1-left-d0", "--seed", "1", "--out", str(out), "--plan", str(plan)]) == 0
    assert cv2.imread(str(plan)) is not None


def test_cli_errors_are_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    assert cli.main(["render", str(bad), "--out", str(tmp_path / "x.png")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "missing 'format'" in err and "Traceback" not in err
    assert cli.main(["render", "frontal-1", "--distance", "900", "--out", str(tmp_path / "x.png")]) == 1
    assert "distances_cm" in capsys.readouterr().err


@pytest.mark.parametrize("change, expected", [
    (lambda o: o["boxes"][0]["surface"].update(contrast=5), "boxes[0].surface.contrast: 5 is outside [0.0, 1.0]"),
    (lambda o: o["boxes"][0]["surface"].update(texel_m="big"), "boxes[0].surface.texel_m: expected a number"),
])
def test_a_surface_error_carries_its_prefix_once(change, expected, tmp_path):
    message = _error(mutate(change), tmp_path)
    assert message.count("scenario ") == 1 and message.count("bad.json") == 1, message
    assert expected in message
