"""Scenarios: a world, a start pose, a goal, and which box plays which part (format: docs/scenarios.md).

A scenario file is JSON. The catalogue in hil_tests/scenarios/ holds the paper's cases
(Figures 12 to 17); :func:`approach_frames` flies the drone from the start along +x and renders
the frames at which the LIDAR reads 150, 135 and 120 cm.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
from dataclasses import dataclass

import numpy as np

from .flaws import AutoExposure, CameraFlaws, Motion
from .geometry import Camera, Pose
from .model import ROOM_FACES, Box, Room, World
from .renderer import lidar_distance, render
from .textures import DEFAULT_CONTRAST, Surface

FORMAT_VERSION = 2          # what scenario_to_json writes
FORMATS = (1, 2)            # what parse_scenario reads: 1, one frontal box; 2, any number of them
SCENARIO_DIR = pathlib.Path(__file__).resolve().parents[3] / "scenarios"
ROOM_DIR = SCENARIO_DIR / "rooms"
ROLES = ("frontal", "side", "fixed", "other")
SIDES = ("left", "right")

# The passage test of free_sides: the AR.Drone 2.0 with its indoor hull is 0.52 m across; a
# lane of 0.75 m leaves about 0.12 m each side. The lane runs alongside the frontal obstacle from
# 0.5 m before its front face to 0.5 m past its back face, after which the drone can turn back
# in behind it.
LANE_WIDTH_M = 0.75
LANE_MARGIN_M = 0.5
# Box key "preferred_by" (format 2): how the preferred side is judged (see Obstacle).
PREFERRED_BY = ("shorter",)


@dataclass(frozen=True)
class Obstacle:
    """One frontal obstacle along the way: the box index, its preferred side ("left", "right" or
    None) and the sides where a path past it exists.

    preferred_by: None, or "shorter" (format 2): the preferred side is the shorter way round from
    where the drone meets the box (``closedloop.obstacle_passages``), which from the flight line
    is ``preferred_side``. A slalom's: the drone meets the next box wherever its return to the line
    got to, and from there the other way round may be as short or shorter."""

    index: int
    preferred_side: str | None = None
    free_sides: tuple = SIDES
    preferred_by: str | None = None


@dataclass(frozen=True)
class Scenario:
    """A world with a start pose and a goal, and the roles of its boxes.

    obstacles: every frontal obstacle, nearest the start first (format 2 may have several);
    frontal, preferred_side and free_sides are the first one's (what a single-obstacle case
    asks). side: index of the first side box or None. roles: the role of each box ("frontal",
    "side", "fixed" or "other").
    """

    name: str
    world: World
    start: Pose
    goal: float
    frontal: int
    side: int | None = None
    preferred_side: str | None = None
    free_sides: tuple = SIDES
    roles: tuple = ()
    description: str = ""
    paper: str = ""
    path: pathlib.Path | None = None
    obstacles: tuple = ()

    def __post_init__(self):
        if not self.obstacles:   # built by hand with one frontal box: it is the only obstacle
            object.__setattr__(self, "obstacles", (Obstacle(self.frontal, self.preferred_side, self.free_sides),))

    @property
    def frontal_boxes(self) -> tuple:
        """The frontal boxes, in the order of ``obstacles``."""
        return tuple(self.world.boxes[o.index] for o in self.obstacles)

    @property
    def frontal_box(self) -> Box:
        return self.world.boxes[self.frontal]

    @property
    def side_box(self) -> Box | None:
        return None if self.side is None else self.world.boxes[self.side]


# ----------------------------------------------------------------------------- parsing

class _Located(ValueError):
    """A scenario error that already carries its prefix (file and JSON path): never prefixed again."""


class _Where:
    """Prefix of error messages: the file and the JSON path of the bad value."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, path: str, message: str):
        raise _Located(f"scenario {self.source}: {path}: {message}")


def _expect_keys(where, path, obj, required, optional):
    if not isinstance(obj, dict):
        where.fail(path, f"expected an object, got {type(obj).__name__}")
    missing = [k for k in required if k not in obj]
    if missing:
        where.fail(path, f"missing {', '.join(repr(k) for k in missing)}")
    unknown = [k for k in obj if k not in required and k not in optional]
    if unknown:
        where.fail(path, f"unknown key {', '.join(repr(k) for k in unknown)} "
                         f"(allowed: {', '.join(list(required) + list(optional))})")


def _num(where, path, value, lo=None, hi=None):
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        where.fail(path, f"expected a number, got {json.dumps(value)}")
    if lo is not None and value < lo:
        where.fail(path, f"{value} is below {lo}" if hi is None else f"{value} is outside [{lo}, {hi}]")
    if hi is not None and value > hi:
        where.fail(path, f"{value} is above {hi}" if lo is None else f"{value} is outside [{lo}, {hi}]")
    return float(value)


def _vec(where, path, value, positive=False):
    if not isinstance(value, list) or len(value) != 3:
        where.fail(path, f"expected [x, y, z] (3 numbers), got {json.dumps(value)}")
    return tuple(_num(where, f"{path}[{i}]", v, lo=1e-3 if positive else None) for i, v in enumerate(value))


def _parse_surface(where, path, obj, base_dir: pathlib.Path) -> Surface:
    _expect_keys(where, path, obj, ("kind",), ("image", "texel_m", "contrast", "colour", "tint"))
    kind = obj["kind"]
    if kind not in ("texture", "low_contrast", "uniform"):
        where.fail(f"{path}.kind", f"{json.dumps(kind)} is not one of texture, low_contrast, uniform")
    image = obj.get("image")
    if kind != "uniform":
        if not isinstance(image, str):
            where.fail(f"{path}.image", "a texture needs an image: a bundled name or a file path")
        candidate = base_dir / image
        if candidate.is_file():
            image = str(candidate)
    try:
        return Surface(
            kind=kind, image=image,
            texel_m=_num(where, f"{path}.texel_m", obj.get("texel_m", 0.002), 1e-5, 1.0),
            contrast=_num(where, f"{path}.contrast", obj.get("contrast", DEFAULT_CONTRAST), 0.0, 1.0),
            colour=tuple(obj.get("colour", (200, 200, 200))),
            tint=tuple(obj.get("tint", (1.0, 1.0, 1.0))),
        )
    except _Located:
        raise
    except ValueError as exc:
        where.fail(path, str(exc).removeprefix("surface."))


def _parse_room(where, path, obj, base_dir: pathlib.Path) -> Room:
    if isinstance(obj, str):
        candidates = [base_dir / obj, ROOM_DIR / f"{obj}.json", ROOM_DIR / obj]
        file = next((c for c in candidates if c.is_file()), None)
        if file is None:
            where.fail(path, f"no room file {obj!r} (looked in {base_dir} and {ROOM_DIR})")
        obj = _read_json(file)
        where = _Where(f"{where.source} (room {file.name})")
        base_dir = file.parent
    _expect_keys(where, path, obj, ("size",), ("walls", *ROOM_FACES, "description"))
    size = _vec(where, f"{path}.size", obj["size"], positive=True)
    surfaces = {}
    if "walls" in obj:
        wall = _parse_surface(where, f"{path}.walls", obj["walls"], base_dir)
        surfaces.update({n: wall for n in ROOM_FACES if n.startswith("wall_")})
    for name in ROOM_FACES:
        if name in obj:
            surfaces[name] = _parse_surface(where, f"{path}.{name}", obj[name], base_dir)
    return Room(size=size, **surfaces)


def _parse_pose(where, path, obj) -> Pose:
    _expect_keys(where, path, obj, ("x", "y", "z"), ("yaw_deg", "pitch_deg", "roll_deg"))
    return Pose(*(_num(where, f"{path}.{k}", obj[k]) for k in ("x", "y", "z")),
                *(_num(where, f"{path}.{k}", obj.get(k, 0.0), -180, 180) for k in ("yaw_deg", "pitch_deg", "roll_deg")))


def _read_json(file: pathlib.Path):
    try:
        text = file.read_text(encoding="utf-8")
    except OSError as exc:
        raise ValueError(f"scenario {file}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ValueError(f"scenario {file}: not a UTF-8 text file") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"scenario {file}: invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}") from None


def _parse_sides(where, path, obj, default) -> tuple:
    preferred = obj.get("preferred_side")
    if preferred not in (None, *SIDES):
        where.fail(f"{path}preferred_side", f"{json.dumps(preferred)} is not one of left, right, null")
    free = obj.get("free_sides", list(default))
    if not isinstance(free, list) or any(s not in SIDES for s in free) or len(set(free)) != len(free):
        where.fail(f"{path}free_sides", f"expected a list of distinct \"left\"/\"right\", got {json.dumps(free)}")
    if preferred is not None and preferred not in free:
        where.fail(f"{path}preferred_side", f"{preferred!r} is not among free_sides {free}")
    return preferred, tuple(s for s in SIDES if s in free)


def parse_scenario(obj, *, source: str = "<dict>", base_dir=None, path=None) -> Scenario:
    """Build a Scenario from the decoded JSON object (format 1 or 2); ValueError names the bad field."""
    where = _Where(source)
    base_dir = pathlib.Path(base_dir) if base_dir is not None else pathlib.Path.cwd()
    if not isinstance(obj, dict):
        where.fail("top level", f"expected an object, got {type(obj).__name__}")
    version = obj.get("format")
    if version not in FORMATS or isinstance(version, bool):
        if "format" not in obj:
            where.fail("top level", "missing 'format'")
        where.fail("format", f"expected 1 or 2, got {json.dumps(version)}")
    top_optional = ("room", "description", "paper") + (("preferred_side", "free_sides") if version == 1 else ())
    _expect_keys(where, "top level", obj, ("format", "name", "boxes", "start", "goal_x"), top_optional)
    name = obj["name"]
    if not isinstance(name, str) or not name:
        where.fail("name", "expected a non-empty string")
    room = _parse_room(where, "room", obj.get("room", "hangar"), base_dir)
    if not isinstance(obj["boxes"], list) or not obj["boxes"]:
        where.fail("boxes", "expected a non-empty list of boxes")
    boxes, roles = [], []
    box_keys = ("name", "role", "yaw_deg") + (("preferred_side", "free_sides", "preferred_by") if version == 2 else ())
    for i, b in enumerate(obj["boxes"]):
        p = f"boxes[{i}]"
        _expect_keys(where, p, b, ("position", "size", "surface"), box_keys)
        role = b.get("role", "other")
        if role not in ROLES:
            where.fail(f"{p}.role", f"{json.dumps(role)} is not one of {', '.join(ROLES)}")
        if role != "frontal" and ("preferred_side" in b or "free_sides" in b or "preferred_by" in b):
            where.fail(p, "preferred_side, free_sides and preferred_by belong to a box of role \"frontal\"")
        if b.get("preferred_by") not in (None, *PREFERRED_BY):
            where.fail(f"{p}.preferred_by", f"{json.dumps(b['preferred_by'])} is not one of {', '.join(PREFERRED_BY)}, null")
        if b.get("preferred_by") is not None and b.get("preferred_side") is None:
            where.fail(f"{p}.preferred_by", "needs the preferred_side seen from the flight line")
        bname = b.get("name", f"box{i}")
        if not isinstance(bname, str):
            where.fail(f"{p}.name", "expected a string")
        box = Box(position=_vec(where, f"{p}.position", b["position"]),
                  size=_vec(where, f"{p}.size", b["size"], positive=True),
                  surface=_parse_surface(where, f"{p}.surface", b["surface"], base_dir),
                  yaw_deg=_num(where, f"{p}.yaw_deg", b.get("yaw_deg", 0.0), -360, 360), name=bname)
        corners = box.corners()
        if not (np.all(corners >= room.lo - 1e-9) and np.all(corners <= room.hi + 1e-9)):
            where.fail(f"{p}", f"box {bname!r} does not fit in the room (x 0..{room.size[0]}, "
                               f"y +-{room.size[1] / 2}, z 0..{room.size[2]})")
        boxes.append(box)
        roles.append(role)
    frontal = [i for i, r in enumerate(roles) if r == "frontal"]
    side = [i for i, r in enumerate(roles) if r == "side"]
    if version == 1:
        if len(frontal) != 1:
            where.fail("boxes", f"exactly one box must have role \"frontal\", found {len(frontal)}")
        if len(side) > 1:
            where.fail("boxes", f"at most one box may have role \"side\", found {len(side)}")
    elif not frontal:
        where.fail("boxes", "at least one box must have role \"frontal\"")
    world = World(room=room, boxes=tuple(boxes))
    start = _parse_pose(where, "start", obj["start"])
    if not room.contains(start.position):
        where.fail("start", "the start pose is outside the room")
    for i, box in enumerate(boxes):
        if box.contains(start.position):
            where.fail("start", f"the start pose is inside box {i} ({box.name!r})")
    goal = _num(where, "goal_x", obj["goal_x"], 0.0, room.size[0])
    if goal <= start.x:
        where.fail("goal_x", f"{goal} is not ahead of the start (x = {start.x})")
    for i in frontal:
        xmin, xmax, _, _ = boxes[i].footprint()
        if not start.x < xmin < goal:
            field = "goal_x" if version == 1 else f"boxes[{i}]"
            where.fail(field, f"the frontal box {boxes[i].name!r} (x {xmin:.2f} to {xmax:.2f}) must lie between "
                              f"the start and the goal")
    obstacles = []
    for i in sorted(frontal, key=lambda k: boxes[k].footprint()[0]):
        if version == 1:
            preferred, free = _parse_sides(where, "", obj, SIDES)
        else:   # the default of format 2: the geometry says which sides are free
            preferred, free = _parse_sides(where, f"boxes[{i}].", obj["boxes"][i], passable_sides(world, i))
        obstacles.append(Obstacle(i, preferred, free, obj["boxes"][i].get("preferred_by") if version == 2 else None))
    for key in ("description", "paper"):
        if not isinstance(obj.get(key, ""), str):
            where.fail(key, "expected a string")
    first = obstacles[0]
    return Scenario(name=name, world=world, start=start, goal=goal, frontal=first.index,
                    side=side[0] if side else None, preferred_side=first.preferred_side,
                    free_sides=first.free_sides, roles=tuple(roles),
                    description=obj.get("description", ""), paper=obj.get("paper", ""), path=path,
                    obstacles=tuple(obstacles))


def load_scenario(path_or_name) -> Scenario:
    """Load a scenario from a JSON file, or by name from the catalogue (hil_tests/scenarios/).

    Raises ValueError with the file and the field at fault for a bad file.
    """
    if isinstance(path_or_name, Scenario):
        return path_or_name
    if not isinstance(path_or_name, (str, pathlib.Path)):
        raise ValueError(f"scenario: expected a file path or a catalogue name, got {type(path_or_name).__name__}")
    file = pathlib.Path(path_or_name)
    if not file.is_file():
        named = SCENARIO_DIR / f"{path_or_name}.json"
        if named.is_file():
            file = named
        else:
            raise ValueError(f"scenario: {str(path_or_name)!r} is neither a file nor a catalogue name "
                             f"(see `python -m hilrig.world list`)")
    obj = _read_json(file)
    return parse_scenario(obj, source=str(file), base_dir=file.parent, path=file)


def catalogue() -> dict:
    """Every scenario of hil_tests/scenarios/, by name, in file-name order."""
    out = {}
    for file in sorted(SCENARIO_DIR.glob("*.json")):
        s = load_scenario(file)
        if s.name in out:
            raise ValueError(f"scenario {file}: name {s.name!r} is already used by {out[s.name].path}")
        out[s.name] = s
    return out


def scenario_to_json(s: Scenario) -> dict:
    """The JSON object of a scenario (room written out in full)."""
    room = s.world.room
    room_obj = {"size": list(room.size)}
    for name in ROOM_FACES:
        room_obj[name] = getattr(room, name).to_json()
    boxes = []
    roles = list(s.roles or ("other",) * len(s.world.boxes))
    by_index = {o.index: o for o in s.obstacles}
    for i, box in enumerate(s.world.boxes):
        role = "frontal" if i in by_index else ("other" if roles[i] == "frontal" else roles[i])
        b = {"name": box.name, "role": role, "position": list(box.position), "size": list(box.size),
             "surface": box.surface.to_json()}
        if box.yaw_deg:
            b["yaw_deg"] = box.yaw_deg
        if i in by_index:
            b["preferred_side"] = by_index[i].preferred_side
            b["free_sides"] = list(by_index[i].free_sides)
            if by_index[i].preferred_by:
                b["preferred_by"] = by_index[i].preferred_by
        boxes.append(b)
    start = dataclasses.asdict(s.start)
    return {"format": FORMAT_VERSION, "name": s.name, "description": s.description, "paper": s.paper,
            "room": room_obj, "boxes": boxes, "start": start, "goal_x": s.goal}


# ----------------------------------------------------------------------------- geometry of the cases

def passable_sides(world: World, frontal: int, *, lane_width_m: float = LANE_WIDTH_M,
                   margin_m: float = LANE_MARGIN_M) -> tuple:
    """The sides ("left" = +y, "right" = -y) of the frontal box with a free lane past it.

    The lane is ``lane_width_m`` wide, beside the frontal box's footprint, from ``margin_m``
    before its front to ``margin_m`` past its back; a side is free when no other box and no wall
    intrudes into it.
    """
    xmin, xmax, ymin, ymax = world.boxes[frontal].footprint()
    lanes = {"left": (ymax, ymax + lane_width_m), "right": (ymin - lane_width_m, ymin)}
    lo, hi = world.room.lo, world.room.hi
    free = []
    for side in SIDES:
        y0, y1 = lanes[side]
        if y0 < lo[1] or y1 > hi[1]:
            continue
        blocked = False
        for i, box in enumerate(world.boxes):
            if i == frontal:
                continue
            bx0, bx1, by0, by1 = box.footprint()
            if bx0 < xmax + margin_m and bx1 > xmin - margin_m and by0 < y1 - 1e-9 and by1 > y0 + 1e-9:
                blocked = True
                break
        if not blocked:
            free.append(side)
    return tuple(free)


# ----------------------------------------------------------------------------- approach

@dataclass(frozen=True)
class Jitter:
    """Randomisation of an approach for the benchmarks (used only when an rng is given).

    Per approach (the line flown): uniform lateral offset in +-lateral_m, altitude offset in
    +-altitude_m, heading in +-yaw_deg, light factor in ``light`` and noise sigma (grey levels)
    in ``noise_sigma``. Per frame (the drone wobbles): yaw, pitch and roll within
    +-frame_yaw_deg, +-pitch_deg, +-roll_deg, lateral drift within +-frame_lateral_m and light
    within +-frame_light (auto-exposure). Degraded frames only: pitch and roll rates within
    +-rate_deg_s and a yaw rate within +-yaw_rate_deg_s during the exposure (motion blur and
    rolling-shutter skew of the wobble; an estimate: a hovering AR.Drone 2.0 rocks by 1 to 2
    degrees at 1 to 2 Hz, peak rates of about 10 degrees/s).
    """

    lateral_m: float = 0.10
    altitude_m: float = 0.10
    yaw_deg: float = 3.0
    pitch_deg: float = 1.5
    roll_deg: float = 1.5
    frame_yaw_deg: float = 0.5
    frame_lateral_m: float = 0.01
    light: tuple = (0.8, 1.2)
    frame_light: float = 0.03
    noise_sigma: tuple = (0.5, 3.0)
    rate_deg_s: float = 10.0
    yaw_rate_deg_s: float = 5.0

    @classmethod
    def none(cls) -> "Jitter":
        return cls(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, (1.0, 1.0), 0.0, (0.0, 0.0), 0.0, 0.0)


DEFAULT_JITTER = Jitter()


def pose_at_distance(world: World, pose: Pose, distance_m: float, *, beam_deg: float = 0.0,
                     x_max: float | None = None) -> Pose:
    """The first pose on the flight from ``pose`` along +x (attitude kept) where the LIDAR reads
    ``distance_m``; ValueError when it never does before ``x_max`` (the front wall)."""
    x_max = world.room.hi[0] if x_max is None else x_max
    x = pose.x
    reading = lidar_distance(world, pose, beam_deg=beam_deg)
    if reading < distance_m:
        raise ValueError(f"distances_cm: the LIDAR already reads {reading * 100:.1f} cm at the start "
                         f"(x = {pose.x:.2f} m), closer than {distance_m * 100:.1f} cm")
    hx = pose.heading()[0]
    if hx < 0.2:
        raise ValueError(f"pose: the heading (yaw {pose.yaw_deg:g}, pitch {pose.pitch_deg:g} degrees) does not "
                         f"point forward along +x, the direction of the approach")
    # March forward: a step of (reading - target) * hx lands exactly on a face square to x; the
    # cap keeps a box that enters the beam on the way from being jumped over.
    for _ in range(10000):
        if abs(reading - distance_m) < 1e-5:
            return pose.moved(x=x)
        step = min((reading - distance_m) * hx, 0.1)
        nxt = x + step
        if nxt >= x_max:
            break
        r_next = lidar_distance(world, pose.moved(x=nxt), beam_deg=beam_deg)
        if r_next < distance_m - 1e-5:
            lo, hi = x, nxt  # the reading jumped past the target: bisect the jump
            for _ in range(60):
                mid = (lo + hi) / 2
                if lidar_distance(world, pose.moved(x=mid), beam_deg=beam_deg) >= distance_m:
                    lo = mid
                else:
                    hi = mid
            return pose.moved(x=hi)
        x, reading = nxt, r_next
    raise ValueError(f"distances_cm: the LIDAR never reads {distance_m * 100:.1f} cm on the flight "
                     f"from x = {pose.x:.2f} m")


APPROACH_SPEED_M_S = 0.30  # the ground station's default cruise speed (docs/flying.md)


def approach_frames(scenario, distances_cm=(150, 135, 120), *, rng=None, jitter: Jitter = DEFAULT_JITTER,
                    camera: Camera = Camera(), beam_deg: float = 0.0, degraded: bool = False,
                    speed_m_s: float = APPROACH_SPEED_M_S) -> list:
    """The frames of the approach to the frontal obstacle when the LIDAR reads each distance.

    Parameters
    ----------
    scenario : Scenario or str
        A scenario or a catalogue name / file.
    distances_cm : sequence of float
        LIDAR readings (cm) that trigger the frames, decreasing as the drone approaches.
    rng : numpy.random.Generator, optional
        When given, the approach is randomised as ``jitter`` describes (pose, light, noise);
        when omitted, the drone flies exactly from ``scenario.start`` along +x and the frames are
        noise-free at light 1.0.
    jitter : Jitter
    camera : Camera
    beam_deg : float
        LIDAR beam width for :func:`lidar_distance` (0: the single axis ray).
    degraded : bool
        Take the frames with a real camera's flaws: ``camera.flaws``, or the AR.Drone 2.0 front
        camera's (:class:`CameraFlaws`) when the camera has none; the drone flies at
        ``speed_m_s`` during each exposure (motion blur, rolling shutter), wobbling as ``jitter``
        says when an rng is given, and one auto-exposure runs across the frames (settled on the
        first). The poses and LIDAR readings are those of the clean frames.
    speed_m_s : float
        Approach speed during the exposures of degraded frames (m/s).

    Returns
    -------
    list of RenderResult
        One per distance, with ``pose`` and ``lidar_m`` (the reading, metres) filled in.
    """
    scenario = load_scenario(scenario)
    if not isinstance(jitter, Jitter):
        raise ValueError(f"jitter: expected a Jitter, got {type(jitter).__name__}")
    try:
        distances = [float(d) for d in distances_cm]
    except (TypeError, ValueError):
        raise ValueError(f"distances_cm: expected numbers, got {distances_cm!r}") from None
    if not distances or any(not (1.0 <= d <= 4000.0) for d in distances):
        raise ValueError(f"distances_cm: expected readings in [1, 4000] cm, got {distances_cm!r}")
    if not isinstance(degraded, bool):
        raise ValueError(f"degraded: expected True or False, got {degraded!r}")
    if not isinstance(speed_m_s, (int, float)) or not 0.0 <= speed_m_s <= 5.0:
        raise ValueError(f"speed_m_s: expected a speed in [0, 5] m/s, got {speed_m_s!r}")
    if not isinstance(camera, Camera):
        raise ValueError(f"camera: expected a Camera, got {type(camera).__name__}")
    if degraded and camera.flaws is None:
        camera = dataclasses.replace(camera, flaws=CameraFlaws())
    exposure = AutoExposure() if degraded else None
    # the wobble's rates come from a child generator, so that the poses, light and noise drawn
    # from rng are those of the clean frames
    wobble = rng.spawn(1)[0] if degraded and rng is not None else None
    world = scenario.world
    start = scenario.start
    light, noise = 1.0, 0.0
    line = start
    if rng is not None:
        j = jitter
        u = lambda a: float(rng.uniform(-a, a)) if a > 0 else 0.0  # noqa: E731
        line = start.moved(y=start.y + u(j.lateral_m), z=start.z + u(j.altitude_m),
                           yaw_deg=start.yaw_deg + u(j.yaw_deg))
        light = float(rng.uniform(*j.light))
        noise = float(rng.uniform(*j.noise_sigma))
    frames = []
    for d in distances:
        pose = line
        frame_light = light
        if rng is not None:
            pose = line.moved(y=line.y + u(jitter.frame_lateral_m), yaw_deg=line.yaw_deg + u(jitter.frame_yaw_deg),
                              pitch_deg=line.pitch_deg + u(jitter.pitch_deg),
                              roll_deg=line.roll_deg + u(jitter.roll_deg))
            frame_light = light * (1.0 + u(jitter.frame_light))
        pose = pose_at_distance(world, pose, d / 100.0, beam_deg=beam_deg, x_max=scenario.goal)
        if degraded:
            motion = _approach_motion(pose, speed_m_s, jitter, wobble)
            if not frames:
                # the camera has been flying before the first trigger: its exposure has settled
                probe = render(world, pose, camera, light=frame_light, anisotropy=1.0, msaa=False, truth=False)
                exposure.settle(float(np.mean(probe.image)), camera.flaws)
            frame = render(world, pose, camera, light=frame_light, noise_sigma=noise, rng=rng, motion=motion,
                           exposure=exposure)
        else:
            frame = render(world, pose, camera, light=frame_light, noise_sigma=noise, rng=rng)
        frames.append(dataclasses.replace(frame, lidar_m=lidar_distance(world, pose, beam_deg=beam_deg)))
    return frames


def _approach_motion(pose: Pose, speed_m_s: float, jitter: Jitter, rng) -> Motion:
    """The camera's motion during a degraded frame's exposure: the approach along the heading,
    and the wobble's attitude rates when an rng is given."""
    heading = pose.heading()
    rates = (0.0, 0.0, 0.0)
    if rng is not None:
        rates = (float(rng.uniform(-1, 1)) * jitter.yaw_rate_deg_s, float(rng.uniform(-1, 1)) * jitter.rate_deg_s,
                 float(rng.uniform(-1, 1)) * jitter.rate_deg_s)
    return Motion(vx=speed_m_s * float(heading[0]), vy=speed_m_s * float(heading[1]), vz=0.0,
                  yaw_rate_deg_s=rates[0], pitch_rate_deg_s=rates[1], roll_rate_deg_s=rates[2])
