"""The camera's renderer (OpenGL, :mod:`.glrender`), its reference ray caster, and the LIDAR's
true distance.

:func:`render` draws through OpenGL and then applies the camera's optics and sensor (lens
distortion, PSF blur, vignetting, exposure gain, noise: :mod:`.flaws`). :func:`raycast` is the
former renderer, kept as the reference the tests compare :func:`render` with (depth, labels,
SSIM), and the LIDAR's rays (:func:`ray_distances`) are cast by it.

The ray caster: one ray per pixel, all at once in numpy: the room is a slab (each ray leaves it through the
nearest of its three exit planes), each box a slab test in its own frame, restricted to the
rectangle of the image its projected corners cover. Textures are read trilinearly from their mip
chains (two bilinear cv2.remap lookups blended), the level chosen from the footprint of the
pixel on the surface, so a far or slanted surface is low-passed instead of aliased.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from .geometry import Camera, Pose, camera_rays32
from .model import World

ROOM_LABEL = -1
NEAR_M = 1e-3  # a box corner closer than this to the camera plane disables the screen-rectangle cull


@dataclass(frozen=True)
class RenderResult:
    """One rendered frame.

    image: (H, W, 3) uint8, BGR (OpenCV order).
    depth: (H, W) float32, metres along the optical axis (0 where the camera is inside a box).
    labels: (H, W) int16, -1 for the room (walls, floor, ceiling), i for ``world.boxes[i]``.
    (depth and labels are None from ``render(..., truth=False)``.)
    pose, camera: where it was rendered from; light, noise_sigma: the image conditions used.
    lidar_m: the LIDAR's true distance from that pose (metres), when the caller computed it.
    gain: the exposure gain the frame was taken with (1.0 without auto-exposure).
    """

    image: np.ndarray
    depth: np.ndarray
    labels: np.ndarray
    pose: Pose
    camera: Camera
    light: float = 1.0
    noise_sigma: float = 0.0
    lidar_m: float | None = None
    gain: float = 1.0


@functools.lru_cache(maxsize=1)
def _normal_quantiles() -> np.ndarray:
    from scipy.special import ndtri

    table = ndtri((np.arange(65536) + 0.5) / 65536).astype(np.float32)
    table.setflags(write=False)
    return table


def gaussian_noise(rng, shape) -> np.ndarray:
    """Standard normal float32 samples, drawn as 16-bit uniforms through the inverse CDF.

    Four times faster than ``rng.standard_normal`` for a frame; the tails are cut at 4.3 sigma.
    """
    return np.take(_normal_quantiles(), rng.integers(0, 65536, shape, dtype=np.uint16))


def _check_inputs(world, pose, camera, light, noise_sigma):
    if not isinstance(world, World):
        raise ValueError(f"world: expected a World, got {type(world).__name__}")
    if not isinstance(pose, Pose):
        raise ValueError(f"pose: expected a Pose, got {type(pose).__name__}")
    if not isinstance(camera, Camera):
        raise ValueError(f"camera: expected a Camera, got {type(camera).__name__}")
    if not isinstance(light, (int, float)) or not 0.0 <= light <= 10.0:
        raise ValueError(f"light: expected a number in [0, 10], got {light!r}")
    if not isinstance(noise_sigma, (int, float)) or not 0.0 <= noise_sigma <= 255.0:
        raise ValueError(f"noise_sigma: expected a number in [0, 255] grey levels, got {noise_sigma!r}")


def _box_rect(box, pose, camera):
    """Image rectangle (r0, r1, c0, c1) that can contain the box, or None when it is not in view."""
    uv, depth = camera.project(box.corners(), pose)
    if np.all(depth <= NEAR_M):
        return None
    if np.any(depth <= NEAR_M):
        return 0, camera.height, 0, camera.width
    c0 = max(0, int(math.floor(uv[:, 0].min())) - 1)
    c1 = min(camera.width, int(math.ceil(uv[:, 0].max())) + 2)
    r0 = max(0, int(math.floor(uv[:, 1].min())) - 1)
    r1 = min(camera.height, int(math.ceil(uv[:, 1].max())) + 2)
    if c0 >= c1 or r0 >= r1:
        return None
    return r0, r1, c0, c1


def _cast(world: World, origin: np.ndarray, dirs: list, inv: list, pose=None, camera=None):
    """Nearest hit of rays from ``origin`` with directions ``dirs`` = [dx, dy, dz] (same shape).

    ``inv`` holds 1 / d per axis. Returns (t, face): the ray parameter of the hit (distance in
    units of |d|) and the face id (room 0..5, box i: 6 + 6 i + k). With ``pose`` and ``camera``
    given the rays are the image's and boxes are culled to their screen rectangles; otherwise
    every ray is tested against every box.
    """
    room = world.room
    shape = dirs[0].shape
    dtype = dirs[0].dtype  # keep float32 images in float32 (a float64 scalar would promote)
    if not room.contains(origin):
        return np.zeros(shape, dtype), np.full(shape, 4, np.int16)  # outside: "floor" at 0
    o = origin.astype(dtype)
    lo, hi = room.lo.astype(dtype), room.hi.astype(dtype)
    # From inside, a ray leaves each slab through the plane ahead of it: the larger of the two
    # plane parameters (the other is negative). The nearest of the three exits is the room hit.
    exits = [np.maximum((hi[a] - o[a]) * inv[a], (lo[a] - o[a]) * inv[a]) for a in range(3)]
    y_first = exits[1] < exits[0]
    t = np.minimum(exits[0], exits[1])
    z_first = exits[2] < t
    np.minimum(t, exits[2], out=t)
    axis = y_first.view(np.int8) * ~z_first + 2 * z_first.view(np.int8)
    positive = ((axis == 0) & (dirs[0] > 0)) | ((axis == 1) & (dirs[1] > 0)) | ((axis == 2) & (dirs[2] > 0))
    face = (2 * axis + positive).astype(np.int16)

    for i, box in enumerate(world.boxes):
        if pose is not None:
            rect = _box_rect(box, pose, camera)
            if rect is None:
                continue
            r0, r1, c0, c1 = rect
            window = (slice(r0, r1), slice(c0, c1))
        else:
            window = ...
        rot = box.rotation()
        o_local = ((origin - box.centre) @ rot).astype(dtype)
        if box.yaw_deg % 360.0 == 0.0:
            d_local = [d[window] for d in dirs]
            inv_local = [v[window] for v in inv]
        else:
            dx, dy, dz = (d[window] for d in dirs)
            c, s = dtype.type(rot[0, 0]), dtype.type(rot[1, 0])
            d_local = [c * dx + s * dy, c * dy - s * dx, dz]
            with np.errstate(divide="ignore"):
                inv_local = [1.0 / d for d in d_local]
        half = box.half.astype(dtype)
        with np.errstate(invalid="ignore"):
            # fmin/fmax skip the NaN of 0 * inf (a ray parallel to a face, starting on its
            # plane): the other bound is then +-inf and the ray misses, as a grazing ray should
            near, far = [], []
            for a in range(3):
                t1 = (-half[a] - o_local[a]) * inv_local[a]
                t2 = (half[a] - o_local[a]) * inv_local[a]
                near.append(np.fmin(t1, t2))
                far.append(np.fmax(t1, t2))
        t_far = np.minimum(np.minimum(far[0], far[1]), far[2])
        y_near = near[1] > near[0]
        t_near = np.maximum(near[0], near[1])
        z_near = near[2] > t_near
        np.maximum(t_near, near[2], out=t_near)
        t_hit = np.maximum(t_near, dtype.type(0))
        t_win = t[window]
        hit = (t_near <= t_far) & (t_far > 0) & (t_hit < t_win)
        if not hit.any():
            continue
        near_axis = y_near.view(np.int8) * ~z_near + 2 * z_near.view(np.int8)
        # a ray going +a enters through the -a face (k = 2a), one going -a through +a (2a + 1)
        from_negative = (((near_axis == 0) & (d_local[0] > 0)) | ((near_axis == 1) & (d_local[1] > 0))
                         | ((near_axis == 2) & (d_local[2] > 0)))
        box_face = 2 * near_axis.astype(np.int16) + ~from_negative + np.int16(6 + 6 * i)
        np.copyto(t_win, t_hit, where=hit)
        np.copyto(face[window], box_face, where=hit)
    return t, face


def _world_dirs(pose: Pose, camera: Camera):
    ry, rz = camera_rays32(camera)
    rot = pose.rotation().astype(np.float32)
    dirs = [rot[a, 0] + rot[a, 1] * ry + rot[a, 2] * rz for a in range(3)]
    with np.errstate(divide="ignore"):
        inv = [np.float32(1.0) / d for d in dirs]
    return dirs, inv


# Rotated-grid 4-sample pattern (pixel units): it resolves near-horizontal and near-vertical
# edges into 5 levels each, where a single ray per pixel draws a staircase whose steps a detector
# takes for corners.
EDGE_SUBSAMPLES = np.array([[-0.125, -0.375], [0.375, -0.125], [0.125, 0.375], [-0.375, 0.125]])


def _shade(world: World, origin, dirs, t, face, fx: float, light: float) -> np.ndarray:
    """Radiance (float32, grey levels, shape of ``t`` + (3,)) of the hits ``t``, ``face``.

    Arrays must be 2-D (cv2.remap's maps).
    """
    faces = world.faces
    atlas = world.atlas
    f = face.astype(np.intp)

    def per_pixel(table):
        return np.take(table, f)

    # u = au . (o + t d) + bu = (au . o + bu) + t (au . d): the first term is per face
    o = np.asarray(origin, np.float64)
    du = per_pixel(faces.au[:, 0]) * dirs[0]
    dv = per_pixel(faces.av[:, 0]) * dirs[0]
    cos_term = per_pixel(faces.normal[:, 0]) * dirs[0]
    for a in (1, 2):
        du += per_pixel(faces.au[:, a]) * dirs[a]
        dv += per_pixel(faces.av[:, a]) * dirs[a]
        cos_term += per_pixel(faces.normal[:, a]) * dirs[a]
    u = per_pixel((faces.au @ o + faces.bu).astype(np.float32))
    v = per_pixel((faces.av @ o + faces.bv).astype(np.float32))
    u += t * du
    v += t * dv
    # Tile by mirroring: fold u into [0, 2 w) and reflect the second half, w - |u - w|, so
    # level 0 is read in [0, w]; level l then reads u * 2**-l, inside its level, and the
    # half-texel shift to texel centres lands in the mirrored border.
    tex = per_pixel(faces.texture)
    w0 = np.take(atlas.w, tex)
    h0 = np.take(atlas.h, tex)
    for coord, size in ((u, w0), (v, h0)):
        coord -= np.floor(coord / (2 * size)) * (2 * size)
        coord -= size
        np.abs(coord, out=coord)
        np.subtract(size, coord, out=coord)

    # Footprint of a pixel on the surface, metres: t / (fx |d . n|) with d scaled to body x = 1;
    # the mip level is log2 of it in texels (0: a texel per pixel or larger).
    np.abs(cos_term, out=cos_term)
    np.maximum(cos_term, np.float32(0.02), out=cos_term)
    with np.errstate(divide="ignore"):
        level = np.log2(t * per_pixel(1.0 / (np.float32(fx) * faces.texel_m)) / cos_term)
    np.clip(level, 0.0, atlas.n_levels - 1, out=level)  # t = 0 (inside a box) gives -inf: level 0
    base = np.floor(level)
    frac = level - base
    cell = tex * (atlas.n_levels + 1) + base.astype(np.intp)
    scale = np.exp2(-base)
    x_origin = np.take(atlas.x0c, tex)

    samples = []
    for step in (0, 1):
        if step:
            cell += 1
            scale *= np.float32(0.5)
        x = u * scale + x_origin
        y = v * scale + np.take(atlas.y0c_flat, cell)
        samples.append(cv2.remap(atlas.image, x, y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE))
    # trilinear: blend the two levels (blendLinear divides by the weights' sum, here 1)
    blended = cv2.blendLinear(samples[0], samples[1], np.float32(1.0) - frac, frac)
    colour = blended.astype(np.float32)
    colour *= per_pixel(faces.shade * np.float32(light))[..., None]
    return colour


def _antialias_edges(world, pose, camera, face, colour, light):
    """Replace the colour of pixels on a silhouette or crease by the mean of 4 sub-pixel rays."""
    edge = np.zeros(face.shape, bool)
    step_x = face[:, 1:] != face[:, :-1]
    step_y = face[1:, :] != face[:-1, :]
    edge[:, 1:] |= step_x
    edge[:, :-1] |= step_x
    edge[1:, :] |= step_y
    edge[:-1, :] |= step_y
    rows, cols = np.nonzero(edge)
    if rows.size == 0:
        return
    u = cols[:, None] + EDGE_SUBSAMPLES[None, :, 0]
    v = rows[:, None] + EDGE_SUBSAMPLES[None, :, 1]
    rot = pose.rotation()
    body_y = -(u - camera.cx) / camera.fx
    body_z = -(v - camera.cy) / camera.fy
    dirs = [(rot[a, 0] + rot[a, 1] * body_y + rot[a, 2] * body_z).astype(np.float32) for a in range(3)]
    with np.errstate(divide="ignore"):
        inv = [np.float32(1.0) / d for d in dirs]
    t, sub_face = _cast(world, pose.position, dirs, inv)
    sub = _shade(world, pose.position, dirs, t, sub_face, camera.fx, light)
    colour[rows, cols] = sub.mean(axis=1)


def raycast(world: World, pose: Pose, camera: Camera = Camera(), *, light: float = 1.0,
            noise_sigma: float = 0.0, rng=None) -> RenderResult:
    """Render the camera view of ``world`` from ``pose`` by casting rays in numpy (the reference).

    The pinhole camera only (``camera.flaws`` is ignored); 26 to 76 ms a frame where
    :func:`render` takes a few.

    Parameters
    ----------
    world : World
    pose : Pose
        Camera position (m) and attitude (degrees).
    camera : Camera
        Pinhole model; 640x360, 62 degrees horizontal field of view by default.
    light : float
        Factor on every radiance (1.0 nominal, 0.6 dim, 1.3 bright); saturates at 255.
    noise_sigma : float
        Standard deviation of additive Gaussian sensor noise, grey levels (0 to 255).
    rng : numpy.random.Generator, optional
        Source of the noise; a fixed default seed when omitted, so a render is reproducible.

    Returns
    -------
    RenderResult
        ``image`` (H, W, 3) uint8 BGR, ``depth`` (H, W) float32 metres along the optical axis,
        ``labels`` (H, W) int16 (-1 room, i for ``world.boxes[i]``). Depth and labels are those
        of the ray through each pixel's centre; the image integrates each pixel's area at
        silhouettes and creases (4 rays), then blurs by the camera's PSF.
    """
    _check_inputs(world, pose, camera, light, noise_sigma)
    origin = pose.position
    dirs, inv = _world_dirs(pose, camera)
    t, face = _cast(world, origin, dirs, inv, pose, camera)
    colour = _shade(world, origin, dirs, t, face, camera.fx, light)
    _antialias_edges(world, pose, camera, face, colour, light)
    if camera.psf_sigma_px > 0:
        colour = cv2.GaussianBlur(colour, (0, 0), camera.psf_sigma_px)
    if noise_sigma > 0:
        gen = rng if rng is not None else np.random.default_rng(0)
        # the same noise on the three channels: the grey image a detector sees has exactly
        # noise_sigma, and it costs a third of the draws
        colour += (gaussian_noise(gen, t.shape) * np.float32(noise_sigma))[..., None]
    # rounding and saturation at 255 by OpenCV (faster than numpy's clip and cast); the max
    # first, because convertScaleAbs would fold negative noise back up
    image = cv2.convertScaleAbs(cv2.max(colour, 0.0))
    inside = t <= 0
    if inside.any():
        image[inside] = 0  # the lens is inside an obstacle: nothing to see
    return RenderResult(image=image, depth=t, labels=np.take(world.faces.label, face.astype(np.intp)),
                        pose=pose, camera=camera, light=float(light), noise_sigma=float(noise_sigma))


def _check_extras(motion, exposure):
    from .flaws import AutoExposure, Motion

    if motion is not None and not isinstance(motion, Motion):
        raise ValueError(f"motion: expected a Motion or None, got {type(motion).__name__}")
    if exposure is not None and not isinstance(exposure, AutoExposure):
        raise ValueError(f"exposure: expected an AutoExposure or None, got {type(exposure).__name__}")


def _blocked(world: World, pose: Pose, camera: Camera):
    """Depth 0 and the label the ray caster gives when the lens is inside a box or outside the
    room (nothing to see), else None."""
    origin = pose.position
    if world.room.contains(origin):
        box = world.box_at(origin)
        if box is None:
            return None
        label = box
    else:
        label = ROOM_LABEL
    shape = (camera.height, camera.width)
    return np.zeros(shape + (3,), np.uint8), np.zeros(shape, np.float32), np.full(shape, label, np.int16)


def _bands(pose: Pose, camera: Camera, view, motion, world_size):
    """The rolling-shutter bands and motion-blur sub-frames of a frame, as :meth:`GLRenderer.draw`
    takes them: (row0, row1, sub-frame clips, truth clip, truth axis, sub-frame axes)."""
    from .flaws import shutter_times, subframe_offsets
    from .glrender import clip_matrix, depth_axis

    flaws = camera.flaws

    far = 2.0 * float(np.linalg.norm(world_size)) + 1.0

    def at(p):
        return clip_matrix(p, view.width, view.height, view.fx, view.fy, view.cx, view.cy, far), depth_axis(p)

    if flaws is None or motion is None or motion.still:
        clip, axis = at(pose)
        return [(0, view.height, [clip], clip, axis, [axis])]
    row_pitch = flaws.readout_s / max(1, camera.height - 1)
    subs = subframe_offsets(flaws)
    bands = []
    for row0, row1, t in shutter_times(flaws, view.height, view.cy, row_pitch):
        frames = [at(motion.pose_at(pose, t + s)) for s in subs]
        clip, axis = at(motion.pose_at(pose, t))
        bands.append((row0, row1, [f[0] for f in frames], clip, axis, [f[1] for f in frames]))
    return bands


def render(world: World, pose: Pose, camera: Camera = Camera(), *, light: float = 1.0,
           noise_sigma: float = 0.0, rng=None, motion=None, exposure=None, anisotropy: float = 16.0,
           msaa: bool = True, truth: bool = True) -> RenderResult:
    """Render the camera view of ``world`` from ``pose`` (OpenGL, then the camera's optics).

    Parameters
    ----------
    world : World
    pose : Pose
        Camera position (m) and attitude (degrees); with ``motion``, the pose at the middle of
        the exposure of the image's centre row.
    camera : Camera
        Pinhole model; 640x360, 62 degrees horizontal field of view by default. With
        ``camera.flaws`` (``Camera.degraded()``) the picture also gets the AR.Drone 2.0 camera's
        lens distortion, vignetting, rolling shutter, motion blur and sensor noise.
    light : float
        Factor on every radiance (1.0 nominal, 0.6 dim, 1.3 bright); saturates at 255.
    noise_sigma : float
        Standard deviation of additive Gaussian noise, grey levels (0 to 255), on top of the
        sensor noise of ``camera.flaws``.
    rng : numpy.random.Generator, optional
        Source of the noise; a fixed default seed when omitted, so a render is reproducible.
    motion : Motion, optional
        The camera's velocity and attitude rates during the frame: motion blur and rolling-shutter
        skew (with ``camera.flaws``; ignored without).
    exposure : AutoExposure, optional
        Auto-exposure state, kept by the caller across the frames of a sequence: the frame is
        taken with its gain, then the gain steps towards the target brightness for the next.
    anisotropy : float
        Anisotropic filtering of the textures (1 to 16; 1: trilinear only, the ray caster's look).
        On a CPU renderer (llvmpipe) 16 costs about three times the fragment work of 1.
    msaa : bool
        4x multisample anti-aliasing of silhouettes and creases (off: one sample per pixel).
    truth : bool
        Also render depth and labels (off: ``depth`` and ``labels`` are None; what a simulated
        camera that only streams pictures needs).

    Returns
    -------
    RenderResult
        ``image`` (H, W, 3) uint8 BGR, ``depth`` (H, W) float32 metres along the optical axis,
        ``labels`` (H, W) int16 (-1 room, i for ``world.boxes[i]``). Depth and labels are those
        of each pixel's centre (through the lens's distortion, at the time its row is read);
        the image integrates each pixel's area (4 samples), then blurs by the camera's PSF.

    Raises
    ------
    ValueError
        A bad argument, named.
    GLUnavailableError
        No OpenGL context can be created on this machine (an OSError).
    """
    from .flaws import SourceView, add_sensor_noise, distortion_maps, vignette_map
    from .glrender import renderer

    _check_inputs(world, pose, camera, light, noise_sigma)
    _check_extras(motion, exposure)
    if not isinstance(anisotropy, (int, float)) or isinstance(anisotropy, bool) or not 1.0 <= anisotropy <= 16.0:
        raise ValueError(f"anisotropy: expected a number in [1, 16], got {anisotropy!r}")
    for name, flag in (("msaa", msaa), ("truth", truth)):
        if not isinstance(flag, bool):
            raise ValueError(f"{name}: expected True or False, got {flag!r}")
    flaws = camera.flaws
    gain = exposure.gain if exposure is not None else 1.0
    blocked = _blocked(world, pose, camera)
    if blocked is not None:
        image, depth, labels = blocked
        if not truth:
            depth = labels = None
        return RenderResult(image=image, depth=depth, labels=labels, pose=pose, camera=camera, light=float(light),
                            noise_sigma=float(noise_sigma), gain=gain)
    if flaws is not None and flaws.distorted:
        view, map_x, map_y = distortion_maps(camera)
    else:
        view = SourceView(camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy)
    gl = renderer()
    bands = _bands(pose, camera, view, motion, world.room.size)
    colour, depth, labels = gl.draw(world, view, bands, float(light) * gain, anisotropy=float(anisotropy), msaa=msaa,
                                    truth=truth)
    if truth:
        labels = labels.astype(np.int16)
        depth = depth.copy()
    noisy = noise_sigma > 0 or (flaws is not None and (flaws.read_noise_dn > 0 or flaws.shot_noise_dn > 0))
    if flaws is None and not noisy and colour.dtype == np.uint8:
        # the pinhole camera without noise: the blur on the 8-bit picture itself (SIMD, no copies)
        image = cv2.GaussianBlur(colour, (0, 0), camera.psf_sigma_px) if camera.psf_sigma_px > 0 else colour.copy()
        return RenderResult(image=image, depth=depth, labels=labels, pose=pose, camera=camera, light=float(light),
                            noise_sigma=float(noise_sigma), gain=gain)
    colour = colour.astype(np.float32)
    if flaws is not None and flaws.distorted:
        colour = cv2.remap(colour, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        if truth:
            depth = cv2.remap(depth, map_x, map_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
            labels = cv2.remap(labels, map_x, map_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
    if camera.psf_sigma_px > 0:
        colour = cv2.GaussianBlur(colour, (0, 0), camera.psf_sigma_px)
    if flaws is not None:
        colour *= vignette_map(camera)
    gen = (rng if rng is not None else np.random.default_rng(0)) if noisy else None
    if noise_sigma > 0:
        colour += (gaussian_noise(gen, colour.shape[:2]) * np.float32(noise_sigma))[..., None]
    if flaws is not None and gen is not None:
        # a child generator: the caller's stream advances as for a clean frame
        add_sensor_noise(colour, flaws, gen.spawn(1)[0], gaussian_noise)
    image = cv2.convertScaleAbs(cv2.max(colour, 0.0))
    if exposure is not None and flaws is not None:
        exposure.update(float(np.mean(cv2.mean(image)[:3])), flaws)
    return RenderResult(image=image, depth=depth, labels=labels, pose=pose, camera=camera, light=float(light),
                        noise_sigma=float(noise_sigma), gain=gain)


def ray_distances(world: World, origins, directions) -> tuple[np.ndarray, np.ndarray]:
    """Distances (m) along unit rays to the nearest surface, and the label hit (-1 room).

    origins: (3,) shared by all rays, directions: (N, 3); directions are normalised here.
    """
    origin = np.asarray(origins, np.float64)
    d = np.atleast_2d(np.asarray(directions, np.float64))
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    dirs = [d[:, a].copy() for a in range(3)]
    with np.errstate(divide="ignore"):
        inv = [1.0 / x for x in dirs]
    t, face = _cast(world, origin, dirs, inv)
    return t, world.faces.label[face.astype(np.intp)]


def _nan_min(a: float, b: float) -> float:
    """min that skips a NaN, as numpy.fmin."""
    return b if a != a else a if b != b else min(a, b)


def _nan_max(a: float, b: float) -> float:
    return b if a != a else a if b != b else max(a, b)


def _inverse(d: float) -> float:
    return 1.0 / d if d != 0.0 else math.copysign(math.inf, d)


def _one_ray_distance(world: World, origin, direction) -> float:
    """The distance (m) along one unit ray to the nearest surface: :func:`_cast`'s arithmetic on
    Python floats. The simulated LIDAR asks this 200 times a simulated second; numpy's overhead
    on a single ray made it a fifth of a core, held under the GIL the camera and the ground
    station share."""
    room = world.room
    ox, oy, oz = (float(v) for v in origin)
    lo, hi = room.lo, room.hi
    if not (lo[0] < ox < hi[0] and lo[1] < oy < hi[1] and lo[2] < oz < hi[2]):
        return 0.0
    d = [float(v) for v in direction]
    inv = [_inverse(v) for v in d]
    o = (ox, oy, oz)
    t = min(max((hi[a] - o[a]) * inv[a], (lo[a] - o[a]) * inv[a]) for a in range(3))
    for box in world.boxes:
        bx, by, bz = box.position
        sx, sy, sz = box.size
        rel = (ox - bx, oy - by, oz - (bz + sz / 2.0))
        if box.yaw_deg % 360.0 == 0.0:
            o_local, inv_local = rel, inv
        else:
            c, s = math.cos(math.radians(box.yaw_deg)), math.sin(math.radians(box.yaw_deg))
            o_local = (c * rel[0] + s * rel[1], c * rel[1] - s * rel[0], rel[2])
            inv_local = [_inverse(c * d[0] + s * d[1]), _inverse(c * d[1] - s * d[0]), inv[2]]
        t_near, t_far = -math.inf, math.inf
        for a, half in enumerate((sx / 2.0, sy / 2.0, sz / 2.0)):
            t1 = (-half - o_local[a]) * inv_local[a]
            t2 = (half - o_local[a]) * inv_local[a]
            t_near = max(t_near, _nan_min(t1, t2))
            t_far = min(t_far, _nan_max(t1, t2))
        t_hit = max(t_near, 0.0)
        if t_near <= t_far and t_far > 0 and t_hit < t:
            t = t_hit
    return t


def beam_directions(pose: Pose, beam_deg: float, n_ring: int = 8) -> np.ndarray:
    """The axis of the LIDAR and, when ``beam_deg`` > 0, a ring of rays at half that angle."""
    rot = pose.rotation()
    body = [np.array([1.0, 0.0, 0.0])]
    if beam_deg > 0:
        r = math.tan(math.radians(beam_deg) / 2.0)
        for k in range(n_ring):
            a = 2 * math.pi * k / n_ring
            body.append(np.array([1.0, r * math.cos(a), r * math.sin(a)]))
    return np.array(body) @ rot.T


def lidar_distance(world: World, pose: Pose, *, beam_deg: float = 0.0) -> float:
    """True distance (m) along the heading from the pose to the nearest surface.

    The LIDAR-Lite v3 sits on the drone's nose with its beam on the camera axis; its position is
    taken as the camera's. ``beam_deg`` = 0 casts the single axis ray; a positive value (the
    LIDAR-Lite v3 beam diverges by about 0.5 degree) returns the minimum over the axis and a
    ring of 8 rays at half that angle, as the first return of a real beam would.
    0.0 when the pose is inside a box or outside the room.
    """
    if not isinstance(world, World):
        raise ValueError(f"world: expected a World, got {type(world).__name__}")
    if not isinstance(pose, Pose):
        raise ValueError(f"pose: expected a Pose, got {type(pose).__name__}")
    if not isinstance(beam_deg, (int, float)) or not 0.0 <= beam_deg <= 10.0:
        raise ValueError(f"beam_deg: expected a number in [0, 10], got {beam_deg!r}")
    origin = pose.position
    return min(_one_ray_distance(world, origin, d / np.linalg.norm(d)) for d in beam_directions(pose, beam_deg))
