"""Surfaces of the world and their textures: photographs, low-contrast photographs, plain colours.

The photographs are the ones scikit-image bundles (no download). A texture is mapped at a
physical scale, ``texel_m`` metres per texel of the source image, so its features expand with
the inverse of the distance exactly as a printed picture on a box would. Each texture is stored
with its mip-map chain (box-filtered halvings) so that a far surface is low-passed as a real
camera does, instead of aliasing into features that do not exist.
"""

from __future__ import annotations

import functools
import math
import pathlib
from dataclasses import dataclass

import cv2
import numpy as np

# scikit-image data that ships inside the wheel (checked with scikit-image 0.26: the others,
# e.g. "brain" or "eagle", need pooch and a network connection).
BUNDLED_IMAGES = (
    "astronaut", "brick", "camera", "cat", "cell", "chelsea", "clock", "coffee", "coins",
    "grass", "gravel", "hubble_deep_field", "immunohistochemistry", "moon",
    "page", "retina", "rocket", "text",
)

SURFACE_KINDS = ("texture", "low_contrast", "uniform")

# The paper's poor texture (obstacle 3): at 40 % of its contrast the gravel photograph gives SIFT
# a few tens of keypoints at 135 cm where the full one gives over a thousand; at 30 % almost none.
DEFAULT_CONTRAST = 0.4

# Source images are reduced to this size (longer side) first: the mip chain of a 1411-pixel
# retina would cost memory for detail no box in a 10 m room shows at 640x360.
MAX_TEXTURE_SIDE = 1024
# Mip levels of every photograph: level 0 down to 2**-(N_LEVELS-1) of it; sides are multiples of
# LEVEL_QUANTUM so each halving is exact. 8 levels take a 1 mm texel to a 13 cm one, coarser than
# any pixel footprint in the room.
N_LEVELS = 8
LEVEL_QUANTUM = 2 ** (N_LEVELS - 1)
UNIFORM_SIDE = 4
ATLAS_PAD = 2  # mirrored border around each level, so bilinear lookups at its edges stay inside it


def _number(value, name, lo=None, hi=None):
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ValueError(f"{name}: expected a number, got {value!r}")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ValueError(f"{name}: {value!r} is outside [{lo}, {hi}]")
    return float(value)


def _rgb(value, name):
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise ValueError(f"{name}: expected [r, g, b] (0 to 255), got {value!r}")
    return tuple(_number(c, f"{name}[{i}]", 0, 255) for i, c in enumerate(value))


@dataclass(frozen=True)
class Surface:
    """What a face looks like.

    kind: "texture" (a photograph), "low_contrast" (the photograph with its contrast scaled by
    ``contrast`` around its mean: the paper's poor texture) or "uniform" (``colour``, no texture).
    image: a name of ``BUNDLED_IMAGES`` or a path to a PNG/JPEG file.
    texel_m: metres per texel of the source image. Beyond its size the image continues mirrored
    (picture, mirror image, picture, ...), which tiles without seams.
    tint: RGB factors (0 to 1) applied to the photograph, e.g. to colour a grey one.
    colour: RGB 0 to 255 of a uniform surface.
    """

    kind: str = "uniform"
    image: str | None = None
    texel_m: float = 0.002
    contrast: float = DEFAULT_CONTRAST
    colour: tuple = (200.0, 200.0, 200.0)
    tint: tuple = (1.0, 1.0, 1.0)

    def __post_init__(self):
        if self.kind not in SURFACE_KINDS:
            raise ValueError(f"surface.kind: {self.kind!r} is not one of {', '.join(SURFACE_KINDS)}")
        if self.kind != "uniform":
            if not isinstance(self.image, str) or not self.image:
                raise ValueError(f"surface.image: a {self.kind} surface needs an image name or file")
            if self.image not in BUNDLED_IMAGES:
                if not pathlib.Path(self.image).is_file():
                    raise ValueError(
                        f"surface.image: {self.image!r} is neither a bundled image "
                        f"({', '.join(BUNDLED_IMAGES)}) nor an existing file"
                    )
                # Read it now (cached): a file that is not a picture is refused when the scenario
                # loads, not later in a renderer thread.
                try:
                    source_image(self.image)
                except cv2.error as exc:
                    raise ValueError(f"surface.image: cannot read {self.image!r} as an image ({exc.msg})") from None
        _number(self.texel_m, "surface.texel_m", 1e-5, 1.0)
        _number(self.contrast, "surface.contrast", 0.0, 1.0)
        object.__setattr__(self, "colour", _rgb(self.colour, "surface.colour"))
        tint = tuple(self.tint) if isinstance(self.tint, (list, tuple)) else self.tint
        if not isinstance(tint, tuple) or len(tint) != 3:
            raise ValueError(f"surface.tint: expected [r, g, b] factors (0 to 1), got {self.tint!r}")
        object.__setattr__(self, "tint", tuple(_number(c, f"surface.tint[{i}]", 0, 1) for i, c in enumerate(tint)))

    @classmethod
    def texture(cls, image: str, texel_m: float = 0.002, *, tint=(1.0, 1.0, 1.0)) -> "Surface":
        return cls("texture", image, texel_m, tint=tint)

    @classmethod
    def low_contrast(cls, image: str, texel_m: float = 0.002, *, contrast: float = DEFAULT_CONTRAST, tint=(1.0, 1.0, 1.0)) -> "Surface":
        return cls("low_contrast", image, texel_m, contrast=contrast, tint=tint)

    @classmethod
    def uniform(cls, colour=(200, 200, 200)) -> "Surface":
        return cls("uniform", colour=tuple(colour))

    def texture_key(self) -> tuple:
        """What determines the texels (not the scale): surfaces sharing it share the atlas cell."""
        if self.kind == "uniform":
            return ("uniform", self.colour)
        contrast = self.contrast if self.kind == "low_contrast" else 1.0
        return (self.kind, self.image, contrast, self.tint)

    def to_json(self) -> dict:
        if self.kind == "uniform":
            return {"kind": "uniform", "colour": [round(c, 3) for c in self.colour]}
        out = {"kind": self.kind, "image": self.image, "texel_m": self.texel_m}
        if self.kind == "low_contrast":
            out["contrast"] = self.contrast
        if self.tint != (1.0, 1.0, 1.0):
            out["tint"] = list(self.tint)
        return out


@functools.lru_cache(maxsize=32)
def source_image(image: str) -> tuple[np.ndarray, tuple]:
    """The RGB uint8 photograph as stored, and its (width, height) scale from the source.

    Sides are resized to multiples of LEVEL_QUANTUM (and the longer one to at most
    MAX_TEXTURE_SIDE) so that every mip level is exactly half the previous one; the scales,
    stored / source pixels along each axis, keep the physical size exact.
    """
    if image in BUNDLED_IMAGES:
        import skimage.data

        rgb = np.asarray(getattr(skimage.data, image)())
    else:
        bgr = cv2.imread(image, cv2.IMREAD_COLOR)
        if bgr is None:
            raise ValueError(f"surface.image: cannot read {image!r} as an image")
        rgb = bgr[:, :, ::-1]
    if rgb.dtype == bool:
        rgb = rgb.astype(np.uint8) * 255
    if rgb.dtype != np.uint8:
        rgb = np.clip(rgb * (255.0 if rgb.max() <= 1.0 else 1.0), 0, 255).astype(np.uint8)
    if rgb.ndim == 2:
        rgb = np.repeat(rgb[:, :, None], 3, axis=2)
    rgb = np.ascontiguousarray(rgb[:, :, :3])
    h, w = rgb.shape[:2]
    reduce = min(1.0, MAX_TEXTURE_SIDE / max(h, w))
    size = tuple(max(LEVEL_QUANTUM, LEVEL_QUANTUM * round(n * reduce / LEVEL_QUANTUM)) for n in (w, h))
    if size != (w, h):
        shrinking = size[0] < w or size[1] < h
        rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA if shrinking else cv2.INTER_CUBIC)
    rgb.setflags(write=False)
    return rgb, (size[0] / w, size[1] / h)


@functools.lru_cache(maxsize=64)
def texture_levels(key: tuple) -> tuple:
    """The mip chain (BGR uint8 arrays, level 0 first, N_LEVELS of them) of a texture key."""
    if key[0] == "uniform":
        r, g, b = key[1]
        base = np.empty((UNIFORM_SIDE, UNIFORM_SIDE, 3), dtype=np.uint8)
        base[:] = (round(b), round(g), round(r))
        return (base,) * N_LEVELS  # every level is the same colour: one block serves them all
    _, image, contrast, tint = key
    rgb, _ = source_image(image)
    img = rgb.astype(np.float32) * np.asarray(tint, dtype=np.float32)
    if contrast != 1.0:
        mean = img.reshape(-1, 3).mean(axis=0)
        img = mean + contrast * (img - mean)
    bgr = np.clip(np.rint(img[:, :, ::-1]), 0, 255).astype(np.uint8)
    levels = [np.ascontiguousarray(bgr)]
    for _ in range(N_LEVELS - 1):
        prev = levels[-1]
        levels.append(cv2.resize(prev, (prev.shape[1] // 2, prev.shape[0] // 2), interpolation=cv2.INTER_AREA))
    return tuple(levels)


def surface_texels(surface: Surface) -> tuple[float, float]:
    """Metres per stored level-0 texel along the picture's width and height."""
    if surface.kind == "uniform":
        return 1.0, 1.0
    _, (scale_w, scale_h) = source_image(surface.image)
    return surface.texel_m / scale_w, surface.texel_m / scale_h


@functools.lru_cache(maxsize=16)
def shared_atlas(keys: tuple) -> "TextureAtlas":
    """One atlas per set of textures: the catalogue's 22 worlds use only a handful of sets."""
    return TextureAtlas(keys)


class TextureAtlas:
    """Every texture of a world, with its mip levels, packed into one image for cv2.remap.

    Each texture gets a column; its N_LEVELS levels are stacked down the column, each surrounded
    by a mirrored border, as the renderer tiles a picture by mirroring it (picture, mirror image,
    picture...: a photograph is not periodic, and plain repetition would draw a sharp seam, a
    false edge, at every tile border).
    Level l of a texture is exactly 2**-l of level 0, so a level-0 texel coordinate u reads
    ``x0[texture] + u * 2**-l`` and ``y0[texture, l] + v * 2**-l`` in the atlas. The level
    N_LEVELS repeats the last one so that the trilinear pair (l, l + 1) is always defined.
    """

    def __init__(self, keys):
        self.keys = list(dict.fromkeys(keys))
        chains = [texture_levels(k) for k in self.keys]
        n = len(self.keys)
        self.n_levels = N_LEVELS
        self.x0 = np.zeros(n, np.float32)
        self.y0 = np.zeros((n, N_LEVELS + 1), np.float32)
        self.w = np.zeros(n, np.float32)  # level-0 size in texels
        self.h = np.zeros(n, np.float32)
        pad = ATLAS_PAD
        col_x = 0
        height = 0
        placements = []
        for t, chain in enumerate(chains):
            h0, w0 = chain[0].shape[:2]
            self.x0[t], self.w[t], self.h[t] = col_x + pad, w0, h0
            y = 0
            for lvl in range(N_LEVELS + 1):
                img = chain[min(lvl, N_LEVELS - 1)]
                if lvl == 0 or (lvl < N_LEVELS and img is not chain[lvl - 1]):
                    placements.append((col_x, y, img))
                    cell_y = y
                    y += img.shape[0] + 2 * pad
                self.y0[t, lvl] = cell_y + pad
            height = max(height, y)
            col_x += w0 + 2 * pad
        if col_x >= 32767 or height >= 32767:
            raise ValueError("world: too many textures for one atlas (more than 32767 pixels wide)")
        self.image = np.zeros((height, col_x, 3), np.uint8)
        for x, y, img in placements:
            self.image[y:y + img.shape[0] + 2 * pad, x:x + img.shape[1] + 2 * pad] = np.pad(
                img, ((pad, pad), (pad, pad), (0, 0)), mode="symmetric"
            )
        # atlas coordinates of texel centres: bilinear weights are centred on texels
        self.x0c = self.x0 - np.float32(0.5)
        self.y0c_flat = (self.y0 - np.float32(0.5)).ravel()

    def index(self, key) -> int:
        return self.keys.index(key)
