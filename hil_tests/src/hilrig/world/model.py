"""The world: a rectangular room and box obstacles standing in it.

The room spans x in [0, length] (the back wall at x = 0, the front wall ahead at x = length),
y in [-width/2, width/2] (y = 0 is the centre line) and z in [0, height]. A box is given by the
centre of its bottom face, its size along its own x, y, z, a yaw about the vertical through its
centre, and one surface for its six faces.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from .textures import Surface, TextureAtlas, shared_atlas, surface_texels

ROOM_FACES = ("wall_back", "wall_front", "wall_right", "wall_left", "floor", "ceiling")
BOX_FACES = ("-x", "+x", "-y", "+y", "-z", "+z")

# One light from above and behind the drone's start, plus ambient light; enough that the faces
# of a uniform box differ in brightness (its edges stay visible, as in a lit hangar).
LIGHT_DIRECTION = np.array([-0.5, 0.3, 0.8]) / np.linalg.norm([-0.5, 0.3, 0.8])
AMBIENT = 0.55
DIFFUSE = 0.45


def _vec3(value, name, *, positive=False):
    if not isinstance(value, (list, tuple, np.ndarray)) or len(value) != 3:
        raise ValueError(f"{name}: expected 3 numbers, got {value!r}")
    out = []
    for i, c in enumerate(value):
        if not isinstance(c, (int, float, np.floating, np.integer)) or isinstance(c, bool) or not math.isfinite(c):
            raise ValueError(f"{name}[{i}]: expected a number, got {c!r}")
        if positive and c <= 0:
            raise ValueError(f"{name}[{i}]: must be > 0, got {c!r}")
        out.append(float(c))
    return tuple(out)


@dataclass(frozen=True)
class Box:
    """A box obstacle. position: centre of the bottom face (m); size: (length x, width y, height z)."""

    position: tuple
    size: tuple
    surface: Surface = field(default_factory=Surface)
    yaw_deg: float = 0.0
    name: str = ""

    def __post_init__(self):
        object.__setattr__(self, "position", _vec3(self.position, "box.position"))
        object.__setattr__(self, "size", _vec3(self.size, "box.size", positive=True))
        if not isinstance(self.surface, Surface):
            raise ValueError(f"box.surface: expected a Surface, got {type(self.surface).__name__}")
        if not isinstance(self.yaw_deg, (int, float)) or not math.isfinite(self.yaw_deg):
            raise ValueError(f"box.yaw_deg: expected a number, got {self.yaw_deg!r}")

    @property
    def centre(self) -> np.ndarray:
        x, y, z = self.position
        return np.array([x, y, z + self.size[2] / 2.0])

    @property
    def half(self) -> np.ndarray:
        return np.asarray(self.size) / 2.0

    def rotation(self) -> np.ndarray:
        """Box frame to world frame (a rotation about z by yaw_deg)."""
        c, s = math.cos(math.radians(self.yaw_deg)), math.sin(math.radians(self.yaw_deg))
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def corners(self) -> np.ndarray:
        """The 8 corners in the world frame, shape (8, 3)."""
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
        return self.centre + (signs * self.half) @ self.rotation().T

    def footprint(self) -> tuple[float, float, float, float]:
        """Axis-aligned bounds (xmin, xmax, ymin, ymax) of the box in the world frame."""
        c = self.corners()
        return float(c[:, 0].min()), float(c[:, 0].max()), float(c[:, 1].min()), float(c[:, 1].max())

    def contains(self, point, margin: float = 0.0) -> bool:
        """Whether ``point`` is inside the box grown by ``margin`` metres on every side."""
        local = (np.asarray(point, float) - self.centre) @ self.rotation()
        return bool(np.all(np.abs(local) < self.half + margin))


@dataclass(frozen=True)
class Room:
    """The room: size (length x, width y, height z) in metres, and a surface per wall."""

    size: tuple = (10.0, 9.8, 3.5)
    floor: Surface = field(default_factory=lambda: Surface.uniform((120, 120, 120)))
    ceiling: Surface = field(default_factory=lambda: Surface.uniform((220, 220, 220)))
    wall_front: Surface = field(default_factory=lambda: Surface.uniform((180, 180, 180)))
    wall_back: Surface = field(default_factory=lambda: Surface.uniform((180, 180, 180)))
    wall_left: Surface = field(default_factory=lambda: Surface.uniform((180, 180, 180)))
    wall_right: Surface = field(default_factory=lambda: Surface.uniform((180, 180, 180)))

    def __post_init__(self):
        object.__setattr__(self, "size", _vec3(self.size, "room.size", positive=True))
        for name in ROOM_FACES:
            if not isinstance(getattr(self, name), Surface):
                raise ValueError(f"room.{name}: expected a Surface")

    @property
    def lo(self) -> np.ndarray:
        return np.array([0.0, -self.size[1] / 2.0, 0.0])

    @property
    def hi(self) -> np.ndarray:
        return np.array([self.size[0], self.size[1] / 2.0, self.size[2]])

    def contains(self, point) -> bool:
        p = np.asarray(point, float)
        return bool(np.all(p > self.lo) and np.all(p < self.hi))


@dataclass(frozen=True)
class FaceTable:
    """Per-face parameters of the renderer, indexed by face id (room 0..5, box i: 6 + 6 i + k).

    A face maps a world point p to texel coordinates u = au . p + bu, v = av . p + bv of level 0.
    """

    au: np.ndarray      # (F, 3) float32
    bu: np.ndarray      # (F,)
    av: np.ndarray
    bv: np.ndarray
    normal: np.ndarray  # (F, 3) pointing to the side the face is seen from
    texel_m: np.ndarray  # (F,) metres per level-0 texel (geometric mean of the two axes)
    shade: np.ndarray   # (F,) light on the face (ambient + diffuse)
    texture: np.ndarray  # (F,) int index into the atlas
    label: np.ndarray   # (F,) int16: -1 room, i box i


def _face_frame(normal, up, origin, texels):
    normal = np.asarray(normal, float)
    up = np.asarray(up, float)
    right = np.cross(-normal, up)
    au = right / texels[0]
    av = -up / texels[1]
    return au, -float(au @ origin), av, -float(av @ origin)


@dataclass(frozen=True)
class World:
    """A room and the boxes in it (box i is label i in renders)."""

    room: Room = field(default_factory=Room)
    boxes: tuple = ()

    def __post_init__(self):
        if not isinstance(self.room, Room):
            raise ValueError(f"world.room: expected a Room, got {type(self.room).__name__}")
        boxes = tuple(self.boxes)
        for i, b in enumerate(boxes):
            if not isinstance(b, Box):
                raise ValueError(f"world.boxes[{i}]: expected a Box, got {type(b).__name__}")
        object.__setattr__(self, "boxes", boxes)

    def __getstate__(self):
        # the cached atlas and face table are rebuilt where needed (the renderer process)
        return {k: v for k, v in self.__dict__.items() if k not in ("atlas", "faces")}

    def box_at(self, point, margin: float = 0.0) -> int | None:
        """Index of the first box containing ``point`` (boxes grown by ``margin`` m), or None.

        A simulator's collision test: ``world.box_at(drone_position, margin=hull_radius)``.
        """
        for i, box in enumerate(self.boxes):
            if box.contains(point, margin):
                return i
        return None

    def surfaces(self) -> list:
        return [getattr(self.room, n) for n in ROOM_FACES] + [b.surface for b in self.boxes]

    @functools.cached_property
    def atlas(self) -> TextureAtlas:
        return shared_atlas(tuple(dict.fromkeys(s.texture_key() for s in self.surfaces())))

    @functools.cached_property
    def faces(self) -> FaceTable:
        atlas = self.atlas
        rows = []  # (au, bu, av, bv, normal, texel, texture, label)
        lo, hi = self.room.lo, self.room.hi
        # Room faces, seen from inside: (face, inward normal, texture "up", top-left origin).
        ex, ey, ez = np.eye(3)
        room_faces = {
            "wall_back": (ex, ez, np.array([lo[0], lo[1], hi[2]])),
            "wall_front": (-ex, ez, np.array([hi[0], hi[1], hi[2]])),
            "wall_right": (ey, ez, np.array([hi[0], lo[1], hi[2]])),
            "wall_left": (-ey, ez, np.array([lo[0], hi[1], hi[2]])),
            "floor": (ez, ex, np.array([hi[0], hi[1], lo[2]])),
            "ceiling": (-ez, ex, np.array([hi[0], lo[1], hi[2]])),
        }
        for name in ROOM_FACES:
            normal, up, origin = room_faces[name]
            surface = getattr(self.room, name)
            texels = surface_texels(surface)
            rows.append((*_face_frame(normal, up, origin, texels), normal, math.sqrt(texels[0] * texels[1]),
                         atlas.index(surface.texture_key()), -1))
        for i, box in enumerate(self.boxes):
            rot = box.rotation()
            c, h = box.centre, box.half
            texels = surface_texels(box.surface)
            texel = math.sqrt(texels[0] * texels[1])
            tex = atlas.index(box.surface.texture_key())
            for k in range(6):
                axis, sign = divmod(k, 2)
                n_local = np.zeros(3)
                n_local[axis] = 1.0 if sign else -1.0
                up_local = ez if axis != 2 else ex
                right_local = np.cross(-n_local, up_local)
                # top-left corner as seen from outside: leftmost along "right", topmost along "up"
                origin_local = n_local * h - right_local * (np.abs(right_local) @ h) + up_local * (np.abs(up_local) @ h)
                normal = rot @ n_local
                rows.append((*_face_frame(normal, rot @ up_local, c + rot @ origin_local, texels),
                             normal, texel, tex, i))
        normals = np.array([r[4] for r in rows])
        shade = AMBIENT + DIFFUSE * np.clip(normals @ LIGHT_DIRECTION, 0.0, None)
        return FaceTable(
            au=np.array([r[0] for r in rows], np.float32),
            bu=np.array([r[1] for r in rows], np.float32),
            av=np.array([r[2] for r in rows], np.float32),
            bv=np.array([r[3] for r in rows], np.float32),
            normal=normals.astype(np.float32),
            texel_m=np.array([r[5] for r in rows], np.float32),
            shade=shade.astype(np.float32),
            texture=np.array([r[6] for r in rows], np.int32),
            label=np.array([r[7] for r in rows], np.int16),
        )
