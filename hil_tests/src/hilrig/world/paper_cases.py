"""The paper's experiment as scenario files: the obstacles of Figure 12 and the layouts of
Figures 13 to 17, written into hil_tests/scenarios/ by ``python -m hilrig.world write-catalogue``.

The JSON files are what the rig loads; this module only regenerates them consistently after a
change of the layout below (and documents where each number comes from).

Layout (world frame: x forward, y left): the room of the hangar is 10 m x 9.8 m (section 4);
the drone starts 1 m from the back wall at 1 m altitude and flies along the centre line to
x = 9 m; the frontal obstacle's front face is at x = 5 m. A side obstacle stands beside the
frontal one with a 0.25 m gap ("right next to the frontal obstacle"), its front face d = 0, 60
or 120 cm behind the frontal obstacle's (Figure 13), i.e. 150 + d cm from the drone at the first
frame ("about 210-270 cm from the location of the UAV", section 5). Two fixed obstacles (the red
boxes of Figures 13 and 14) stand near the end of the flight, well off the centre line.
"""

from __future__ import annotations

import json
import pathlib
import re

from .scenario import SCENARIO_DIR, passable_sides

PAPER_FORMAT = 1   # the paper's single-obstacle cases stay in format 1 (which still loads)
MULTI_FORMAT = 2   # several frontal obstacles, each with its own sides
from .model import Box, World

FRONT_FACE_X = 5.0
START = {"x": 1.0, "y": 0.0, "z": 1.0, "yaw_deg": 0.0}
GOAL_X = 9.0
SIDE_GAP_M = 0.25
SIDE_OFFSETS_CM = (0, 60, 120)

# The four obstacles of Figure 12, sizes (x depth, y width, z height) in metres. Textures are
# scaled so that a photograph spans the box's height, as a print glued on it would.
OBSTACLES = {
    1: {"label": "obstacle 1 (good texture)", "size": [0.5, 0.6, 1.5],
        "surface": {"kind": "texture", "image": "astronaut", "texel_m": round(1.5 / 512, 6)}},
    2: {"label": "obstacle 2 (good texture)", "size": [0.5, 0.8, 1.3],
        "surface": {"kind": "texture", "image": "coffee", "texel_m": round(1.3 / 400, 6)}},
    3: {"label": "obstacle 3 (poor texture)", "size": [0.5, 0.7, 1.4],
        "surface": {"kind": "low_contrast", "image": "gravel", "texel_m": 0.0025, "contrast": 0.4,
                    "tint": [0.85, 0.75, 0.6]}},
    4: {"label": "obstacle 4 (texture-less)", "size": [0.5, 0.7, 1.4],
        "surface": {"kind": "uniform", "colour": [205, 200, 190]}},
}
FRONTAL_OF_SIDE_CASES = 2  # the frontal obstacle when a side obstacle is added (Figures 15 to 17)
SIDE_TYPES = (1, 3, 4)      # "only obstacle 1, obstacle 3 and obstacle 4 are used as the side obstacle"

FIXED_BOXES = [
    {"name": "fixed-left", "role": "fixed", "position": [8.0, 3.0, 0.0], "size": [0.6, 0.6, 1.8],
     "surface": {"kind": "uniform", "colour": [170, 50, 40]}},
    {"name": "fixed-right", "role": "fixed", "position": [8.0, -3.0, 0.0], "size": [0.6, 0.6, 1.8],
     "surface": {"kind": "uniform", "colour": [170, 50, 40]}},
]


def _box(kind: int, name: str, role: str, x_front: float, y_centre: float) -> dict:
    size = OBSTACLES[kind]["size"]
    return {"name": name, "role": role, "position": [round(x_front + size[0] / 2, 4), round(y_centre, 4), 0.0],
            "size": size, "surface": OBSTACLES[kind]["surface"]}


def _free_sides(boxes: list) -> list:
    from .scenario import _parse_surface, _Where

    where = _Where("paper_cases")
    world = World(boxes=tuple(Box(tuple(b["position"]), tuple(b["size"]),
                                  _parse_surface(where, "surface", b["surface"], SCENARIO_DIR))
                              for b in boxes))
    return list(passable_sides(world, 0))


def paper_scenarios() -> dict:
    """name -> scenario JSON object, for every case of Figures 14 to 17."""
    out = {}
    for kind in (1, 2, 3, 4):
        boxes = [_box(kind, "frontal", "frontal", FRONT_FACE_X, 0.0), *FIXED_BOXES]
        name = f"frontal-{kind}"
        out[name] = {
            "format": PAPER_FORMAT, "name": name,
            "description": f"Single frontal {OBSTACLES[kind]['label']} on the centre line, 4 m ahead of the start.",
            "paper": f"Figure 12({'abcd'[kind - 1]}), Figure 14({'abcd'[kind - 1]})",
            "room": "hangar", "boxes": boxes, "start": START, "goal_x": GOAL_X,
            "preferred_side": None, "free_sides": _free_sides(boxes),
        }
    frontal = OBSTACLES[FRONTAL_OF_SIDE_CASES]
    figures = {0: ("15", "aligned with"), 60: ("16", "60 cm behind"), 120: ("17", "120 cm behind")}
    for d in SIDE_OFFSETS_CM:
        for n, kind in enumerate(SIDE_TYPES):
            for side, sign in (("left", 1.0), ("right", -1.0)):
                y = sign * (frontal["size"][1] / 2 + SIDE_GAP_M + OBSTACLES[kind]["size"][1] / 2)
                boxes = [_box(FRONTAL_OF_SIDE_CASES, "frontal", "frontal", FRONT_FACE_X, 0.0),
                         _box(kind, "side", "side", FRONT_FACE_X + d / 100.0, y), *FIXED_BOXES]
                away = "right" if side == "left" else "left"
                fig, where = figures[d]
                name = f"side-{kind}-{side}-d{d}"
                out[name] = {
                    "format": PAPER_FORMAT, "name": name,
                    "description": (f"Frontal {frontal['label']}; side {OBSTACLES[kind]['label']} on the {side}, "
                                    f"{where} the frontal one, {SIDE_GAP_M:.2f} m beside it."),
                    "paper": f"Figure 13, Figure {fig}({'abc'[n]})",
                    "room": "hangar", "boxes": boxes, "start": START, "goal_x": GOAL_X,
                    "preferred_side": away, "free_sides": _free_sides(boxes),
                }
    return out


MULTI_GOAL_X = 9.3   # the front wall 0.7 m past the goal line, as in the flight of issue 15
# Obstacles in line 3.5 m apart (front to front): PASS ends 1.31 m past the front face of one (its
# assumed 0.8 m depth, the hull and the margin), and the LIDAR must then read the next one beyond
# the Nano's re-arm distance (165 cm) for a clean approach. Three of them need a longer room.
MULTI_SPACING_M = 3.5
LONG_ROOM, LONG_GOAL_X = "hangar-long", 12.8


def _frontal(kind: int, name: str, x_front: float, y_centre: float, preferred=None, preferred_by=None) -> dict:
    box = _box(kind, name, "frontal", x_front, y_centre)
    box["preferred_side"] = preferred
    if preferred_by:
        box["preferred_by"] = preferred_by
    return box


def _fill_free_sides(boxes: list) -> list:
    """Each frontal box's free_sides from the geometry (passable_sides), written into the file."""
    from .scenario import _parse_surface, _Where

    where = _Where("paper_cases")
    world = World(boxes=tuple(Box(tuple(b["position"]), tuple(b["size"]),
                                  _parse_surface(where, "surface", b["surface"], SCENARIO_DIR))
                              for b in boxes))
    for i, b in enumerate(boxes):
        if b["role"] == "frontal":
            b["free_sides"] = list(passable_sides(world, i))
    return boxes


def multi_scenarios() -> dict:
    """name -> scenario JSON object (format 2) for the cases with several obstacles (the paper's
    question 4): two in line, three staggered, a narrow gap to refuse."""
    out = {}
    boxes = _fill_free_sides([_frontal(2, "first", 3.0, 0.0), _frontal(1, "second", 3.0 + MULTI_SPACING_M, 0.0)])
    out["multi-two-in-line"] = {
        "format": MULTI_FORMAT, "name": "multi-two-in-line",
        "description": ("Two frontal obstacles on the centre line, 3.5 m apart (obstacle 2, then obstacle 1); "
                        "the front wall 0.7 m past the goal line."),
        "paper": "section 6, question 4 (multiple obstacles); issue 15", "room": "hangar",
        "boxes": boxes, "start": START, "goal_x": MULTI_GOAL_X}
    # staggered: each box still covers the centre line, shifted 0.2 m to one side, so from the line
    # the shorter way round (the preferred side) is the other one; judged from where the drone
    # meets the box ("preferred_by": the return to the line after the last one may not be over)
    boxes = _fill_free_sides([_frontal(1, "first", 3.0, 0.0),
                              _frontal(2, "second", 3.0 + MULTI_SPACING_M, 0.2, "right", "shorter"),
                              _frontal(1, "third", 3.0 + 2 * MULTI_SPACING_M, -0.15, "left", "shorter")])
    out["multi-three-staggered"] = {
        "format": MULTI_FORMAT, "name": "multi-three-staggered",
        "description": ("Three frontal obstacles 3.5 m apart in a 14 m room, the second shifted 0.2 m to the left, "
                        "the third 0.15 m to the right: a slalom; the preferred side is the shorter way round from where "
                        "the drone meets each box."),
        "paper": "section 6, question 4 (multiple obstacles)", "room": LONG_ROOM,
        "boxes": boxes, "start": START, "goal_x": LONG_GOAL_X}
    # a barrier across the room with 0.3 m gaps either side of the frontal box: narrower than the
    # drone's 0.52 m hull, so there is no way past; the flight must stop and land before it
    frontal = _frontal(2, "frontal", 5.0, 0.0)
    inner = 0.4 + 0.3              # the frontal box's half width, then the gap
    width = 4.9 - inner
    wall_surface = {"kind": "texture", "image": "brick", "texel_m": 0.004}
    barrier = [{"name": f"barrier-{side}", "role": "other", "size": [0.5, round(width, 4), 1.8],
                "position": [5.25, round(sign * (inner + width / 2), 4), 0.0], "surface": wall_surface}
               for side, sign in (("left", 1.0), ("right", -1.0))]
    boxes = _fill_free_sides([frontal, *barrier])
    out["multi-narrow-gap"] = {
        "format": MULTI_FORMAT, "name": "multi-narrow-gap",
        "description": ("A barrier across the room with a 0.3 m gap either side of the frontal obstacle, "
                        "narrower than the drone: no side is free, the flight must refuse and land before it."),
        "paper": "issue 15 (a narrow gap to refuse)", "room": "hangar",
        "boxes": boxes, "start": START, "goal_x": MULTI_GOAL_X}
    return out


def dumps(obj) -> str:
    """JSON with 2-space indentation, but lists of numbers (positions, sizes, colours) on one line."""
    text = json.dumps(obj, indent=2)
    return re.sub(r"\[\s*([-0-9.eE+,\s]+?)\s*\]",
                  lambda m: "[" + ", ".join(v.strip() for v in m.group(1).split(",")) + "]", text)


def write_catalogue(directory: pathlib.Path = SCENARIO_DIR) -> list:
    """Write every paper scenario as DIRECTORY/NAME.json; returns the paths written."""
    directory = pathlib.Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, obj in {**paper_scenarios(), **multi_scenarios()}.items():
        path = directory / f"{name}.json"
        path.write_text(dumps(obj) + "\n")
        paths.append(path)
    return paths
