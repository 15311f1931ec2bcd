"""OpenGL rasteriser of the world (moderngl on a headless EGL context; llvmpipe without a GPU).

Every face of the room and of the boxes is a quad whose vertices carry their level-0 texel
coordinates (the same ``au . p + bu`` maps as the ray caster's), their shade and their label, so
the interpolated values are exact per pixel. Two passes per frame:

- colour: for one exposure of the whole view, the nearest fragment's colour (depth test, no
  blending, no pre-pass, no band test: each costs llvmpipe a pass over every sample); with
  motion blur's sub-frames or rolling-shutter bands, a depth-only pre-pass per sub-frame, then the
  colour of the visible surface only (depth test "equal or nearer", no depth writes: no texture is
  read for a hidden wall, and additive accumulation counts each sub-frame's visible surface once);
  4x multisampled unless ``msaa=False`` (silhouettes and
  creases integrate the pixel's area); textures read trilinearly from their mip chains with 16x
  anisotropic filtering, tiled by mirroring (each texture is stored with its mirror images, 2 x 2
  pictures, and repeats); the sub-frame poses of motion blur add up in a float target, and
  rolling-shutter bands are rows, each drawn from its own pose; resolved, read back;
- truth: one sample per pixel at its centre (the ray caster's ray), the depth along the optical
  axis written to a float attachment (not the non-linear depth buffer) and the label to an
  integer one.

Visibility is the depth buffer's (near plane at ``NEAR_M``: 0.3 mm of resolution at 10 m, where
the nearest distinct surfaces of a scene are centimetres apart); boxes are drawn before the room
so that the early depth test skips the walls behind them.

One GL context per process, in a renderer process of its own started on first use
(:class:`GLRenderer`): moderngl holds Python's GIL through its GL calls, and llvmpipe rasterises
inside them, so a context in the caller's process would stall every other thread (a simulator's
loop, a ground station) for the whole of each frame; the caller waits on a pipe instead. Worlds are
sent there once; their vertex buffers and the textures stay in small caches.
"""

from __future__ import annotations

import atexit
import collections
import os
import threading
import time

import numpy as np

from .model import World
from .textures import texture_levels

SAMPLES = 4  # MSAA samples: llvmpipe's maximum; a rotated grid resolving edges into 5 levels
# On llvmpipe 4 samples cost about twice the CPU of one (docs/benchmarks/simdrone.md; the
# multisampled clear and resolve alone take as long as a one-sample frame's texturing). Measured
# once by hand (Dec 17, in-process, median CPU of a frame): 2 samples cost as much as 4 (21.6 vs
# 22.3 ms); an FXAA pass as much as MSAA (22.4 vs 21.4 ms, 6.6 without either), and it left
# silhouettes further from MSAA's than no anti-aliasing at all (4.5 vs 3.8 grey levels mean on
# silhouette pixels over the catalogue), and so did blurring the pixels on face boundaries.
ANISOTROPY = 16.0
NEAR_M = 0.02  # geometry nearer than this to the camera plane is clipped (the hull keeps boxes 0.1 m off)
MAX_WORLDS = 32  # vertex buffers kept (the catalogue has 22 scenarios)
MAX_TEXTURES = 64
LP_THREADS = 1  # llvmpipe's rasteriser threads in the renderer process (see GLRenderer)
START_TIMEOUT_S = 120.0  # the renderer process imports numpy, OpenCV, moderngl: long on a loaded machine
DRAW_TIMEOUT_S = 60.0  # a first draw builds a world's textures; a degraded frame on llvmpipe takes seconds

_VERTEX = """
#version 330
uniform mat4 u_clip;
uniform vec4 u_axis;      // depth along the optical axis = dot(u_axis.xyz, p) + u_axis.w
in vec3 in_pos;
in vec2 in_uv;            // level-0 texel coordinates / (2 x level-0 size): 1.0 is picture + mirror
in float in_shade;
in int in_label;
out vec2 v_uv;
out float v_depth;
flat out float v_shade;
flat out int v_label;
invariant gl_Position;  // the depth pre-pass and the colour pass must agree to the bit
void main() {
    gl_Position = u_clip * vec4(in_pos, 1.0);
    v_uv = in_uv;
    v_depth = dot(u_axis.xyz, in_pos) + u_axis.w;
    v_shade = in_shade;
    v_label = in_label;
}
"""

# BANDS: the frame is drawn band by band (rolling shutter); a single exposure of the whole view
# compiles without the test (a fragment shader that may discard costs llvmpipe its early depth test)
_COLOUR = """
#version 330
uniform sampler2D u_tex;
uniform float u_gain;     // 255 * light / sub-frames
uniform vec2 u_rows;      // the rolling-shutter band drawn: rows [x, y)
in vec2 v_uv;
flat in float v_shade;
out vec4 f_colour;
void main() {
#ifdef BANDS
    // the band's own rows exactly (llvmpipe's multisampled scissor lets samples of the next
    // row through, which additive blending would count twice)
    if (gl_FragCoord.y < u_rows.x || gl_FragCoord.y >= u_rows.y) discard;
#endif
    f_colour = vec4(texture(u_tex, v_uv).rgb * (v_shade * u_gain), 1.0);
}
"""

_DEPTH_ONLY = """
#version 330
uniform vec2 u_rows;
void main() {
    if (gl_FragCoord.y < u_rows.x || gl_FragCoord.y >= u_rows.y) discard;
}
"""

def _variant(source: str, *defines: str) -> str:
    """A shader's source with ``#define`` lines after its ``#version`` line."""
    version, rest = source.lstrip().split("\n", 1)
    return "\n".join([version, *(f"#define {d}" for d in defines), rest])

_TRUTH = """
#version 330
uniform vec2 u_rows;
in float v_depth;
flat in int v_label;
layout(location = 0) out float f_depth;
layout(location = 1) out int f_label;
void main() {
    if (gl_FragCoord.y < u_rows.x || gl_FragCoord.y >= u_rows.y) discard;
    f_depth = v_depth;
    f_label = v_label;
}
"""


class GLUnavailableError(OSError):
    """No OpenGL 3.3 context could be created (no EGL, no Mesa driver)."""


_VERTEX_DTYPE = np.dtype([("pos", "f4", 3), ("uv", "f4", 2), ("shade", "f4"), ("label", "i4")])


def face_quads(world: World) -> list:
    """(corners (4, 3) world m, face id) of every face: room 0..5, box i: 6 + 6 i + k."""
    quads = []
    solids = [(world.room.lo + world.room.hi) / 2.0, (world.room.hi - world.room.lo) / 2.0, np.eye(3)]
    boxes = [(b.centre, b.half, b.rotation()) for b in world.boxes]
    for s, (centre, half, rot) in enumerate([solids] + boxes):
        for k in range(6):
            axis, side = divmod(k, 2)
            a1, a2 = [a for a in range(3) if a != axis]
            corners = []
            for c1, c2 in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                local = np.zeros(3)
                local[axis] = half[axis] * (1.0 if side else -1.0)
                local[a1] = c1 * half[a1]
                local[a2] = c2 * half[a2]
                corners.append(centre + rot @ local)
            quads.append((np.array(corners), 6 * s + k))
    return quads


def world_vertices(world: World) -> tuple[np.ndarray, list]:
    """Triangles of every face (6 vertices each), the boxes' first, each part sorted by texture,
    and (texture index, first, count) of each run of one texture."""
    faces, atlas = world.faces, world.atlas
    rows = []
    for corners, f in face_quads(world):
        tex = int(faces.texture[f])
        u = corners @ faces.au[f].astype(np.float64) + float(faces.bu[f])
        v = corners @ faces.av[f].astype(np.float64) + float(faces.bv[f])
        uv = np.stack([u / (2.0 * float(atlas.w[tex])), v / (2.0 * float(atlas.h[tex]))], axis=1)
        rows.append((tex, corners, uv, float(faces.shade[f]), int(faces.label[f])))
    rows.sort(key=lambda r: (r[4] < 0, r[0]))
    verts = np.zeros(6 * len(rows), _VERTEX_DTYPE)
    runs = []
    for i, (tex, corners, uv, shade, label) in enumerate(rows):
        order = [0, 1, 2, 0, 2, 3]
        block = verts[6 * i:6 * i + 6]
        block["pos"] = corners[order]
        block["uv"] = uv[order]
        block["shade"] = shade
        block["label"] = label
        if runs and runs[-1][0] == tex and (label < 0) == runs[-1][3]:
            runs[-1][2] += 6
        else:
            runs.append([tex, 6 * i, 6, label < 0])
    return verts, [tuple(r[:3]) for r in runs]


def mirrored(image: np.ndarray) -> np.ndarray:
    """The picture with its mirror images, 2 x 2: repeating it tiles the picture by mirroring."""
    top = np.concatenate([image, image[:, ::-1]], axis=1)
    return np.ascontiguousarray(np.concatenate([top, top[::-1]], axis=0))


def clip_matrix(pose, width: int, height: int, fx: float, fy: float, cx: float, cy: float,
                far: float = 100.0) -> np.ndarray:
    """World point -> clip coordinates of a pinhole view (rows top-down in window y, as read back).

    With body coordinates b = R^T (p - c) (x forward, y left, z up), the pixel is
    u = cx - fx b_y / b_x, v = cy - fy b_z / b_x with centres at integers; window x = u + 0.5.
    Depth: the usual perspective map of [NEAR_M, far] onto [-1, 1].
    """
    n, f = NEAR_M, far
    rot = pose.rotation()
    to_body = np.eye(4)
    to_body[:3, :3] = rot.T
    to_body[:3, 3] = -rot.T @ pose.position
    proj = np.array([
        [2.0 * (cx + 0.5) / width - 1.0, -2.0 * fx / width, 0.0, 0.0],
        [2.0 * (cy + 0.5) / height - 1.0, 0.0, -2.0 * fy / height, 0.0],
        [(f + n) / (f - n), 0.0, 0.0, -2.0 * f * n / (f - n)],
        [1.0, 0.0, 0.0, 0.0],
    ])
    return proj @ to_body


def depth_axis(pose) -> np.ndarray:
    """(a, b): depth along the optical axis of a world point p is a . p + b."""
    heading = pose.rotation()[:, 0]
    return np.array([*heading, -float(heading @ pose.position)])


def _scissor(view, row0: int, row1: int) -> tuple:
    """The scissor box of a band, a row wider each side (the shaders cut the band exactly)."""
    lo = max(0, row0 - 1)
    return (0, lo, view.width, min(view.height, row1 + 1) - lo)


class _Targets:
    """Framebuffers of one view size, colour format and sample count.

    The colour is 8-bit (the camera's own depth: the final image saturates at 255 anyway) for a
    single exposure, 32-bit float when sub-frames are added up (motion blur). ``frame`` is the
    single-sample picture (the multisampled one resolved into it), read back."""

    def __init__(self, ctx, size, dtype: str, samples: int):
        self.size = size
        self.dtype = dtype
        self.samples = samples
        self.frame = ctx.renderbuffer(size, 4, dtype=dtype)
        self.frame_fbo = ctx.framebuffer([self.frame])
        if samples:
            self.depth_ms = ctx.depth_renderbuffer(size, samples=samples)
            self.colour_fbo = ctx.framebuffer([ctx.renderbuffer(size, 4, samples=samples, dtype=dtype)],
                                              self.depth_ms)
        else:
            self.depth_ms = ctx.depth_renderbuffer(size)
            self.colour_fbo = ctx.framebuffer([self.frame], self.depth_ms)
        self.depth_only_ms = ctx.framebuffer([], self.depth_ms)
        self.depth_t = ctx.renderbuffer(size, 1, dtype="f4")
        self.label_t = ctx.renderbuffer(size, 1, dtype="i4")
        self.truth_fbo = ctx.framebuffer([self.depth_t, self.label_t], ctx.depth_renderbuffer(size))


class GLServer:
    """The GL context and what lives in it, in the process that owns it (the renderer process;
    tests may make one in their own process). ``backend``: glcontext's backend name."""

    def __init__(self, backend: str = "egl"):
        self._backend = backend
        self._ctx = None
        self._worlds: collections.OrderedDict = collections.OrderedDict()
        self._textures: collections.OrderedDict = collections.OrderedDict()
        self._targets: dict = {}
        self.info = {}
        self.last_timings: dict = {}  # seconds of the last draw: "draw" (until the GL finished), "readback"
        self._create()

    def _create(self):
        import moderngl

        try:
            ctx = moderngl.create_standalone_context(backend=self._backend, require=330)
        except Exception as exc:  # glcontext raises bare Exceptions for a missing libEGL or driver
            raise GLUnavailableError(
                f"renderer: no headless OpenGL (EGL) context: {str(exc).strip() or type(exc).__name__}; "
                f"install the Mesa EGL packages (tools/ensure-apt.sh: libegl1 libegl-mesa0 libgl1-mesa-dri)"
            ) from None
        self._ctx = ctx
        self.info = {"renderer": ctx.info.get("GL_RENDERER", "?"), "version": ctx.version_code}
        # per kind of pass: (whole view, band by band)
        self._colour = (ctx.program(vertex_shader=_VERTEX, fragment_shader=_COLOUR),
                        ctx.program(vertex_shader=_VERTEX, fragment_shader=_variant(_COLOUR, "BANDS")))
        self._depth_only = ctx.program(vertex_shader=_VERTEX, fragment_shader=_DEPTH_ONLY)
        self._truth = ctx.program(vertex_shader=_VERTEX, fragment_shader=_TRUTH)
        for prog in self._colour:
            prog["u_tex"] = 0

    # --- caches (GL thread) --------------------------------------------------------------------
    def _texture(self, key):
        tex = self._textures.get(key)
        if tex is not None:
            self._textures.move_to_end(key)
            return tex
        import moderngl

        levels = [mirrored(level) for level in texture_levels(key)]
        base = levels[0]
        tex = self._ctx.texture((base.shape[1], base.shape[0]), 3, base.tobytes())
        if key[0] != "uniform":
            # our own box-filtered chain (the ray caster's), not the driver's
            tex.build_mipmaps(0, len(levels) - 1)
            for lvl in range(1, len(levels)):
                tex.write(levels[lvl].tobytes(), level=lvl)
        else:
            tex.build_mipmaps()
        tex.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
        tex.anisotropy = ANISOTROPY
        tex.repeat_x = tex.repeat_y = True
        self._textures[key] = tex
        while len(self._textures) > MAX_TEXTURES:
            self._textures.popitem(last=False)[1].release()
        return tex

    def _mesh(self, world: World):
        entry = self._worlds.get(id(world))
        if entry is not None and entry[0] is world:
            self._worlds.move_to_end(id(world))
            return entry
        verts, runs = world_vertices(world)
        vbo = self._ctx.buffer(verts.tobytes())
        vao_c = tuple(self._ctx.vertex_array(prog, [(vbo, "3f 2f 1f 4x", "in_pos", "in_uv", "in_shade")])
                      for prog in self._colour)
        vao_t = self._ctx.vertex_array(self._truth, [(vbo, "3f 12x 1i", "in_pos", "in_label")])
        vao_d = self._ctx.vertex_array(self._depth_only, [(vbo, "3f 16x", "in_pos")])
        keys = world.atlas.keys
        textured_runs = [(keys[tex], first, count) for tex, first, count in runs]
        entry = (world, vbo, vao_c, vao_t, vao_d, textured_runs)
        self._worlds[id(world)] = entry
        while len(self._worlds) > MAX_WORLDS:
            _, old = self._worlds.popitem(last=False)
            for obj in (old[1], *old[2], old[3], old[4]):
                obj.release()
        return entry

    def _target(self, size, dtype, samples):
        key = (size, dtype, samples)
        t = self._targets.get(key)
        if t is None:
            if len(self._targets) >= 8:
                self._targets.clear()  # a handful of view sizes in a process; never grows unbounded
            t = self._targets[key] = _Targets(self._ctx, size, dtype, samples)
        return t

    # --- a frame (GL thread) -------------------------------------------------------------------
    def draw(self, world, view, bands, light: float, *, anisotropy: float = ANISOTROPY, msaa: bool = True,
             truth: bool = True):
        """Render ``bands``: a list of (row0, row1, [clip matrices of the sub-frames], truth clip,
        truth axis, [axes of the sub-frames]) of the view ``view`` (a SourceView).

        Returns (colour (H, W, 3) grey levels: uint8 for one sub-frame, float32 for several,
        depth (H, W) float32, labels (H, W) int32); depth and labels are None without ``truth``.
        """
        import moderngl

        ctx = self._ctx
        t_start = time.perf_counter()
        _, _, vao_c, vao_t, vao_d, runs = self._mesh(world)
        size = (view.width, view.height)
        n_sub = len(bands[0][2])
        whole = len(bands) == 1 and bands[0][0] <= 0 and bands[0][1] >= view.height
        dtype = "f1" if n_sub == 1 else "f4"
        tg = self._target(size, dtype, SAMPLES if msaa else 0)
        textures = [(self._texture(key), first, count) for key, first, count in runs]
        for tex, _, _ in textures:
            if tex.anisotropy != anisotropy:
                tex.anisotropy = anisotropy
        prog, vao = (self._colour[0], vao_c[0]) if whole else (self._colour[1], vao_c[1])
        ctx.disable(moderngl.CULL_FACE)
        ctx.enable(moderngl.DEPTH_TEST)
        prog["u_gain"] = (1.0 if dtype == "f1" else 255.0) * light / n_sub
        ctx.scissor = None
        if whole and n_sub == 1:
            # One exposure of the whole view: the nearest fragment's colour simply replaces what
            # was there (no pre-pass, no blending: each costs llvmpipe a pass over every sample);
            # boxes are drawn first, so the early depth test skips the walls behind them.
            ctx.disable(moderngl.BLEND)
            ctx.depth_func = "<"
            tg.colour_fbo.depth_mask = True
            tg.colour_fbo.use()
            tg.colour_fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            prog["u_clip"].write(bands[0][2][0].T.astype("f4").tobytes())
            for tex, first, count in textures:
                tex.use(0)
                vao.render(moderngl.TRIANGLES, vertices=count, first=first)
        else:
            self._accumulate(tg, view, bands, n_sub, prog, vao, vao_d, textures)
        ctx.depth_func = "<"
        ctx.scissor = None
        ctx.disable(moderngl.BLEND)
        if tg.samples:
            ctx.copy_framebuffer(tg.frame_fbo, tg.colour_fbo)
        out = tg.frame_fbo
        ctx.finish()
        t_drawn = time.perf_counter()
        if dtype == "f1":
            colour = np.frombuffer(out.read(components=3, dtype="f1"), np.uint8)
            colour = colour.reshape(view.height, view.width, 3)  # uint8: the caller converts if it must
        else:
            colour = np.frombuffer(out.read(components=4, dtype="f4"), np.float32)
            colour = colour.reshape(view.height, view.width, 4)[..., :3]
        if not truth:
            self.last_timings = {"draw": t_drawn - t_start, "readback": time.perf_counter() - t_drawn}
            return colour, None, None

        truth = self._truth
        tg.truth_fbo.use()
        tg.truth_fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        for row0, row1, _, clip, axis, _ in bands:
            ctx.scissor = _scissor(view, row0, row1)
            truth["u_rows"] = (row0, row1)
            truth["u_clip"].write(clip.T.astype("f4").tobytes())
            truth["u_axis"].write(axis.astype("f4").tobytes())
            vao_t.render(moderngl.TRIANGLES)
        ctx.scissor = None
        depth = np.frombuffer(tg.truth_fbo.read(components=1, attachment=0, dtype="f4"), np.float32)
        labels = np.frombuffer(tg.truth_fbo.read(components=1, attachment=1, dtype="i4"), np.int32)
        self.last_timings = {"draw": t_drawn - t_start, "readback": time.perf_counter() - t_drawn}
        return (colour, depth.reshape(view.height, view.width), labels.reshape(view.height, view.width))

    def _accumulate(self, tg, view, bands, n_sub, prog, vao, vao_d, textures) -> None:
        """Sub-frames (motion blur) and rolling-shutter bands added up in ``tg.colour_fbo``: per
        sub-frame, visibility first (a framebuffer of the depth alone), then one textured fragment
        per visible sample, added to the sub-frames before."""
        import moderngl

        ctx = self._ctx
        depth_prog = self._depth_only
        ctx.blend_func = moderngl.ONE, moderngl.ONE
        ctx.blend_equation = moderngl.FUNC_ADD
        tg.colour_fbo.depth_mask = False  # tests against the pre-pass's depth, never writes it
        tg.colour_fbo.use()
        tg.colour_fbo.clear(0.0, 0.0, 0.0, 0.0)  # colour only: this framebuffer never writes depth
        for sub in range(n_sub):
            ctx.disable(moderngl.BLEND)
            ctx.depth_func = "<"
            tg.depth_only_ms.use()
            ctx.scissor = None
            tg.depth_only_ms.clear(depth=1.0)
            for row0, row1, clips, _, _, _ in bands:
                ctx.scissor = _scissor(view, row0, row1)
                depth_prog["u_rows"] = (row0, row1)
                depth_prog["u_clip"].write(clips[sub].T.astype("f4").tobytes())
                vao_d.render(moderngl.TRIANGLES)
            ctx.enable(moderngl.BLEND)
            ctx.depth_func = "<="
            tg.colour_fbo.use()
            for row0, row1, clips, _, _, _ in bands:
                ctx.scissor = _scissor(view, row0, row1)
                if "u_rows" in prog:
                    prog["u_rows"] = (row0, row1)
                prog["u_clip"].write(clips[sub].T.astype("f4").tobytes())
                for tex, first, count in textures:
                    tex.use(0)
                    vao.render(moderngl.TRIANGLES, vertices=count, first=first)


def _serve(conn, backend: str) -> None:
    """Main of the renderer process: one GLServer, requests from the pipe, one at a time."""
    import pickle

    try:
        server = GLServer(backend)
    except Exception as exc:  # noqa: BLE001 - reported to the parent, which raises it
        conn.send(("error", type(exc).__name__, str(exc)))
        return
    conn.send(("ok", server.info))
    worlds: dict = {}
    while True:
        try:
            request = conn.recv()
        except (EOFError, OSError):
            return
        op = request[0]
        if op == "quit":
            return
        try:
            if op == "forget":
                worlds.pop(request[1], None)
                conn.send(("ok", None))
                continue
            _, token, blob, view, bands, light, options = request
            if blob is not None:
                worlds[token] = pickle.loads(blob)
            c0 = time.process_time()
            colour, depth, labels = server.draw(worlds[token], view, bands, light, **options)
            timings = dict(server.last_timings, cpu=time.process_time() - c0)
            conn.send(("ok", (colour, depth, labels, timings)))
        except Exception as exc:  # noqa: BLE001 - the parent raises it; the process serves on
            conn.send(("error", type(exc).__name__, str(exc)))


class GLRenderer:
    """The process's renderer: a process of its own that owns the GL context (moderngl holds
    Python's GIL through every GL call, so a context in this process would stop every other
    thread, the simulator's loop and the ground station's, for the whole of each frame; waiting
    on a pipe does not). Worlds are sent once and cached there.

    ``last_timings``: seconds of the last draw in the renderer process, "draw" (until the GL
    finished), "readback", and "cpu" (its CPU time, llvmpipe's threads included).
    """

    def __init__(self, backend: str = "egl"):
        import socket
        import subprocess
        import sys
        from multiprocessing.connection import Connection

        # A fresh interpreter (not fork: this process has threads; not multiprocessing's spawn, which
        # re-imports the caller's main script), talking pickles over a socket pair.
        ours, theirs = socket.socketpair()
        env = dict(os.environ)
        # llvmpipe rasterises on one thread of its own unless told otherwise: with one per CPU it
        # takes both cores of a 2-core machine in bursts and the simulated Nano (simavr, paced in
        # real time) falls behind, which shifts its trigger times (LP_NUM_THREADS=2 to compare).
        env.setdefault("LP_NUM_THREADS", str(LP_THREADS))
        with theirs:
            self._process = subprocess.Popen(
                [sys.executable, "-c", "import sys; from hilrig.world.glrender import serve_fd; "
                 "serve_fd(int(sys.argv[1]), sys.argv[2])", str(theirs.fileno()), backend],
                pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL, env=env)
        self._conn = Connection(ours.detach())
        self._lock = threading.Lock()
        self._sent: collections.OrderedDict = collections.OrderedDict()  # id(world) -> world
        self.last_timings: dict = {}
        self.broken = False  # True once the process is gone or stopped answering: renderer() starts another
        reply = self._receive("starting the renderer process", START_TIMEOUT_S)
        if reply[0] != "ok":
            self.close()
            raise GLUnavailableError(reply[2] if reply[1] == "GLUnavailableError" else f"renderer: {reply[2]}")
        self.info = reply[1]

    def _receive(self, what: str, timeout: float = DRAW_TIMEOUT_S):
        try:
            if not self._conn.poll(timeout):
                self.broken = True
                self.close()
                raise GLUnavailableError(f"renderer: the renderer process gave no answer within {timeout:g} s "
                                         f"while {what}")
            return self._conn.recv()
        except (EOFError, OSError) as exc:
            if isinstance(exc, GLUnavailableError):
                raise
            self.broken = True
            code = self._process.poll()
            raise GLUnavailableError(f"renderer: the renderer process died while {what} (exit code {code})") from None

    def draw(self, world, view, bands, light: float, **options):
        """What :meth:`GLServer.draw` returns, drawn in the renderer process."""
        import pickle

        with self._lock:
            key = id(world)
            blob = None
            if self._sent.get(key) is not world:
                blob = pickle.dumps(world, protocol=pickle.HIGHEST_PROTOCOL)
                self._sent[key] = world  # the reference keeps the id from being reused
                while len(self._sent) > MAX_WORLDS:
                    old, _ = self._sent.popitem(last=False)
                    self._send(("forget", old))
                    self._receive("forgetting a world")
            else:
                self._sent.move_to_end(key)
            self._send(("draw", key, blob, view, bands, light, options))
            reply = self._receive("drawing a frame")
        if reply[0] != "ok":
            raise RuntimeError(f"renderer: {reply[1]}: {reply[2]}")
        colour, depth, labels, self.last_timings = reply[1]
        return colour, depth, labels

    def _send(self, message) -> None:
        try:
            self._conn.send(message)
        except (BrokenPipeError, OSError):
            self.broken = True
            code = self._process.poll()
            raise GLUnavailableError(f"renderer: the renderer process is gone (exit code {code})") from None

    def close(self) -> None:
        if self._conn.closed:
            return
        try:
            self._conn.send(("quit",))
        except (BrokenPipeError, OSError):
            pass
        try:
            self._process.wait(timeout=2.0)
        except Exception:  # noqa: BLE001 - subprocess.TimeoutExpired: it is stuck in a draw
            self._process.terminate()
            self._process.wait(timeout=2.0)
        self._conn.close()


_lock = threading.Lock()
_instance: GLRenderer | None = None
_failure: GLUnavailableError | None = None


def renderer() -> GLRenderer:
    """The process's renderer, started on first use; GLUnavailableError when there is no EGL."""
    global _instance, _failure
    with _lock:
        if _failure is not None:
            raise GLUnavailableError(str(_failure))
        if _instance is not None and _instance.broken:
            _instance.close()
            _instance = None  # it died or hung: the next frame starts a new one
        if _instance is None:
            try:
                _instance = GLRenderer()
            except GLUnavailableError as exc:
                _failure = exc
                raise
            atexit.register(_instance.close)
        return _instance


def available() -> bool:
    try:
        renderer()
        return True
    except GLUnavailableError:
        return False



def serve_fd(fd: int, backend: str) -> None:
    """The renderer process's entry point: serve the connection on file descriptor ``fd``."""
    from multiprocessing.connection import Connection

    _serve(Connection(fd), backend)
