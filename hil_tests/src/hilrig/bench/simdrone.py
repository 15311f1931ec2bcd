"""Benchmark of the simulated AR.Drone 2.0's camera: the OpenGL renderer against the former ray caster.

``python -m hilrig.bench simdrone [--frames 40] [--seconds 6] [--flight SCENARIO | --no-flight] [--raycast-flight]``

Measures, in one run on this machine, for the new renderer (``hilrig.world.render``, OpenGL) and
the old one (``hilrig.world.raycast``, numpy):

- per frame: wall and CPU time (all threads of the process, so llvmpipe's too) of one render as
  the simulated drone makes it, of the full-quality render (16x anisotropic filtering, depth and
  labels: ``approach_frames``' frames) and of the degraded camera (the AR.Drone 2.0 flaws while
  flying), and of the H.264 encoding (libx264 through PyAV);
- lockstep throughput: simulated seconds per wall second without video, and with each renderer;
- a real-time run with a raw video client: frames rendered and skipped, the frame rate reached,
  where the time of a frame goes (render = GL draw + read-back + the optics in numpy, encode,
  PaVE) and the latency the client sees against the configured 400 ms;
- real-time closed-loop flights (speed 1.0: simnano, the simulated drone and the ground station's
  runner with its vision, all on this machine), one per anti-aliasing option of the GL camera
  (MSAA 4x, none): frames the ground station decoded per second of flight (the target: 29 of 30),
  the frame-timing error of each trigger's frame (the target: within 33 ms), and the CPU each
  process took per second of flight (``--raycast-flight`` adds a flight with the ray caster).
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import sys
import tempfile
import threading
import time

from hilrig.bench import record

RENDERERS = ("gl", "raycast")
# the closed-loop flights: (label, SimDrone options)
FLIGHTS = (("gl, MSAA 4x", {"renderer": "gl", "msaa": True}), ("gl, no AA", {"renderer": "gl", "msaa": False}))
RAYCAST_FLIGHT = ("raycast", {"renderer": "raycast"})
TARGET_FPS, FRAME_PERIOD_MS = 29.0, 1000.0 / 30.0
DRONE_PROCESS = "ground station + simulated drone (one process)"


def _process_cpu() -> dict:
    """CPU seconds (user + system) of this process and of each of its descendants, by pid:
    (name, seconds); empty where /proc cannot be read (not Linux)."""
    tick = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    procs = {}
    try:
        names = os.listdir("/proc")
    except OSError:
        return {}
    for entry in names:
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", encoding="ascii", errors="replace") as f:
                stat = f.read()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        procs[int(entry)] = (int(fields[1]), stat[stat.index("(") + 1:stat.rindex(")")],
                             (int(fields[11]) + int(fields[12])) / tick)
    me = os.getpid()
    if me not in procs:
        return {}
    out, todo = {me: procs[me][1:]}, [me]
    while todo:
        parent = todo.pop()
        for pid, (ppid, name, cpu) in procs.items():
            if ppid == parent and pid not in out:
                out[pid] = (name, cpu)
                todo.append(pid)
    return out


class _CpuWatch:
    """Samples :func:`_process_cpu` every half second (children end before the flight returns)."""

    def __init__(self):
        self.start = _process_cpu()
        self.last: dict = dict(self.start)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bench-cpu", daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.wait(0.5):
            self.last.update(_process_cpu())

    def stop(self) -> dict:
        """{kind: CPU seconds} of the watch: "ground station + simulated drone" (this process),
        "renderer process", "simnano"; others under "other"."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.last.update(_process_cpu())
        me = os.getpid()
        kinds: dict = {}
        for pid, (name, cpu) in self.last.items():
            used = cpu - self.start.get(pid, (name, 0.0))[1]
            kind = (DRONE_PROCESS if pid == me else
                    "simnano" if "simnano" in name else "renderer process" if name.startswith("python") else "other")
            kinds[kind] = kinds.get(kind, 0.0) + used
        return kinds


def _pct(values, q):
    values = sorted(values)
    return values[min(len(values) - 1, int(q * len(values)))]


def _timed(fn, n, gl=False):
    """(wall ms list, CPU ms list) of ``n`` calls of ``fn(i)``; with ``gl``, the CPU of the
    renderer process (llvmpipe's threads included) is added to this process's."""
    from hilrig.world.glrender import renderer

    wall, cpu = [], []
    for i in range(n):
        w0, c0 = time.perf_counter(), time.process_time()
        fn(i)
        wall.append(1000 * (time.perf_counter() - w0))
        extra = renderer().last_timings.get("cpu", 0.0) if gl else 0.0
        cpu.append(1000 * (time.process_time() - c0 + extra))
    return wall, cpu


def per_frame(scenario: str, frames: int) -> list:
    """Rows (label, wall ms list, CPU ms list) of one render of each kind, and the encoder's."""
    from hilrig.ardrone.scene import Scene
    from hilrig.ardrone.video import H264Encoder
    from hilrig.world import Camera, Motion, load_scenario, raycast, render

    sc = load_scenario(scenario)
    pose = sc.start
    step = lambda i: pose.moved(x=pose.x + 0.02 * i)  # noqa: E731
    scene = Scene.load(scenario)
    images = []
    rows = []
    render(sc.world, pose)  # GL context, meshes, textures: once per process, as the simulator does
    raycast(sc.world, pose)

    def sim_gl(i):
        images.append(render(sc.world, step(i), scene.camera, anisotropy=scene.anisotropy, truth=False).image)

    rows.append(("new: GL, as the simulated drone renders (trilinear, MSAA 4x, no depth/labels), PSF blur included",
                 *_timed(sim_gl, frames, gl=True)))
    rows.append(("new: GL, as the simulated drone with --no-msaa (one sample per pixel), PSF blur included",
                 *_timed(lambda i: render(sc.world, step(i), scene.camera, anisotropy=scene.anisotropy, msaa=False,
                                          truth=False), frames, gl=True)))
    rows.append(("old: numpy ray caster (hilrig.world.raycast)",
                 *_timed(lambda i: raycast(sc.world, step(i)), frames)))
    rows.append(("new: GL, full quality (16x anisotropic, MSAA 4x, depth and labels)",
                 *_timed(lambda i: render(sc.world, step(i)), frames, gl=True)))
    degraded = Camera.degraded()
    moving = Motion(vx=0.3, pitch_rate_deg_s=5.0)
    rows.append(("new: GL, degraded camera flying at 0.3 m/s (4 sub-frames, 12 shutter bands, distortion)",
                 *_timed(lambda i: render(sc.world, step(i), degraded, motion=moving, anisotropy=1.0, truth=False),
                         max(4, frames // 4), gl=True)))
    encoder = H264Encoder()
    rows.append(("encode (libx264)", *_timed(lambda i: encoder.encode(images[i]), len(images))))
    encoder.close()
    return rows


def lockstep(scenario: str) -> dict:
    from hilrig.ardrone import SimDrone
    from hilrig.ardrone.testing import free_address

    out = {}
    for label, kw in (("no video", {"video": False}), ("gl", {"renderer": "gl"}), ("raycast", {"renderer": "raycast"})):
        sim = SimDrone(address=free_address(200), lockstep=True, scenario=scenario, **kw).start()
        try:
            sim.advance(0.1)  # first frame: set-up
            t0 = time.perf_counter()
            sim.advance(2.0)
            out[label] = 2.0 / (time.perf_counter() - t0)
        finally:
            sim.stop()
    return out


def realtime(scenario: str, seconds: float, renderer: str) -> dict:
    from hilrig.ardrone import SimDrone
    from hilrig.ardrone.pave import HEADER_SIZE, unpack_header
    from hilrig.ardrone.testing import free_address

    sim = SimDrone(address=free_address(200), scenario=scenario, latency_ms=400, renderer=renderer).start()
    sock = socket.create_connection((sim.config.address, 5555), timeout=10)
    arrivals = []

    def read():
        buf = b""
        try:
            while True:
                data = sock.recv(1 << 20)
                if not data:
                    return
                now = time.monotonic()
                buf += data
                while len(buf) >= HEADER_SIZE:
                    h = unpack_header(buf)
                    end = h.header_size + h.payload_size
                    if len(buf) < end:
                        break
                    arrivals.append(now - sim.monotonic_of(h.timestamp_ms / 1000.0))
                    buf = buf[end:]
        except OSError:
            return

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    watch = _CpuWatch()
    time.sleep(seconds)
    stats = sim.stats()
    cpu = watch.stop()
    sim_t = sim.t
    sim.stop()
    sock.close()
    reader.join(timeout=5)
    lat = [1000 * a for a in arrivals[3:]] or [float("nan")]
    frames = max(1, stats["frames_rendered"])
    return {"stats": stats, "fps": stats["frames_rendered"] / sim_t, "latency": lat,
            "cpu_ms": {k: 1000.0 * v / frames for k, v in cpu.items()}}


def flight(scenario: str, drone_options: dict) -> dict:
    """One real-time closed-loop flight; frames the ground station decoded per second of flight,
    each trigger's frame-timing error, and the CPU of each process per second of flight."""
    from hilrig.closedloop import fly

    seen = {}

    def hook(runner, rig):
        seen["runner"], seen["rig"] = runner, rig
        seen["t0"] = time.monotonic()
        seen["frames"] = runner.drone.video  # the ground station's ring of decoded frames
        seen["decoded0"] = seen["frames"].total
        seen["cpu"] = _CpuWatch()

    with tempfile.TemporaryDirectory(prefix="bench-simdrone-") as tmp:
        try:
            result = fly(scenario, os.path.join(tmp, "flight"), speed=1.0, max_seconds=150.0,
                         drone_options=drone_options, on_runner=hook)
        finally:
            cpu = seen["cpu"].stop() if "cpu" in seen else {}
        wall = time.monotonic() - seen["t0"]
        decoded = seen["frames"].total - seen["decoded0"]
        sim_stats = seen["rig"].drone.stats()
    frames = result.checks.get("frames", [])
    return {"outcome": f"{result.checks.get('outcome')} ({result.checks.get('reason')})", "wall": wall,
            "decoded": decoded, "fps": decoded / wall, "cpu": {k: v / wall for k, v in cpu.items()},
            "triggers": len(result.checks.get("triggers", [])),
            "rendered_fps": sim_stats["frames_rendered"] / max(1e-9, sim_stats["time_s"]),
            "skipped": sim_stats["frames_skipped"], "stages": sim_stats["stage_ms_mean"],
            "frame_errors_ms": [f.get("error_ms") for f in frames if f.get("error_ms") is not None]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hilrig.bench simdrone", description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40, help="frames for the per-frame timings (default 40)")
    ap.add_argument("--seconds", type=float, default=6.0, help="length of each real-time run (default 6 s)")
    ap.add_argument("--scenario", default="side-1-left-d60", help="scenario to render (default side-1-left-d60)")
    ap.add_argument("--flight", default="side-1-left-d60", metavar="SCENARIO",
                    help="scenario of the real-time closed-loop flights (default side-1-left-d60)")
    ap.add_argument("--no-flight", action="store_true", help="skip the closed-loop flights (about 2 minutes)")
    ap.add_argument("--raycast-flight", action="store_true",
                    help="also fly with the ray caster (it delivers a few frames a second: the flight fails)")
    args = ap.parse_args(argv)
    if args.frames < 2 or args.seconds <= 0:
        print("simdrone bench: --frames must be >= 2 and --seconds > 0", file=sys.stderr)
        return 2
    try:
        from hilrig.world import load_scenario
        from hilrig.world.glrender import renderer

        load_scenario(args.scenario)
        if not args.no_flight:
            load_scenario(args.flight)
        info = renderer().info
    except (ValueError, OSError) as exc:
        print(f"simdrone bench: {exc}", file=sys.stderr)
        return 2

    load0 = os.getloadavg()[0]
    print("per-frame timings ...", flush=True)
    rows = per_frame(args.scenario, args.frames)
    print("lockstep ...", flush=True)
    steps = lockstep(args.scenario)
    runs = {}
    for r in RENDERERS:
        print(f"real-time run, {r} ...", flush=True)
        runs[r] = realtime(args.scenario, args.seconds, r)
    flights = {}
    if not args.no_flight:
        from groundstation.errors import GroundStationError

        for label, options in FLIGHTS + ((RAYCAST_FLIGHT,) if args.raycast_flight else ()):
            print(f"real-time closed-loop flight, {label} ...", flush=True)
            try:
                flights[label] = flight(args.flight, options)
            except (GroundStationError, OSError, RuntimeError, ValueError) as exc:
                print(f"simdrone bench: the {label} flight could not run: {exc}", file=sys.stderr)
                return 1

    lines = [
        f"Scenario {args.scenario}, 640x360 rendered, 640x368 encoded; OpenGL: {info.get('renderer')} "
        f"(GL {info.get('version')}); load average {load0:.1f} at the start, {os.getloadavg()[0]:.1f} at the end, "
        f"on {os.cpu_count()} CPUs. CPU = this process's threads plus, for GL, the renderer process's "
        "(llvmpipe's rasteriser threads too).",
        "",
        "| one frame | wall mean ms | wall p95 ms | CPU mean ms | frames/s (1000 / wall mean) |",
        "| --- | --- | --- | --- | --- |",
    ]
    for label, wall, cpu in rows:
        lines.append(f"| {label} | {statistics.mean(wall):.1f} | {_pct(wall, 0.95):.1f} | {statistics.mean(cpu):.1f} "
                     f"| {1000 / statistics.mean(wall):.1f} |")
    gl_wall = statistics.mean(rows[0][1])
    rc_wall = statistics.mean(rows[2][1])
    lines += ["", f"The simulated drone's render: x{rc_wall / gl_wall:.1f} faster than the ray caster "
              "(wall, same run).",
              "", f"Lockstep: {steps['no video']:.0f} simulated s per wall s without video, {steps['gl']:.2f} with "
              f"the GL camera, {steps['raycast']:.2f} with the ray caster (x{steps['gl'] / steps['raycast']:.1f}).",
              "", "| real-time run, one raw video client | frames rendered | captures skipped | fps reached (of 30) | "
              "render ms (GL draw + read-back) | encode ms | PaVE ms | "
              "latency median / p95 / max ms (400 configured) | CPU ms a frame: drone process / renderer process |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r, run in runs.items():
        st, lat = run["stats"], run["latency"]
        sm = st["stage_ms_mean"]
        gl_part = f" ({sm['gl_draw']:.1f} + {sm['gl_readback']:.1f})" if r == "gl" else ""
        lines.append(f"| {r} ({args.seconds:g} s) | {st['frames_rendered']} | {st['frames_skipped']} | "
                     f"{run['fps']:.1f} | {sm['render']:.1f}{gl_part} | {sm['encode']:.1f} | {sm['pave']:.2f} | "
                     f"{statistics.median(lat):.0f} / {_pct(lat, 0.95):.0f} / {max(lat):.0f} | "
                     f"{run['cpu_ms'].get(DRONE_PROCESS, 0.0):.1f} / {run['cpu_ms'].get('renderer process', 0.0):.1f} |")
    if flights:
        lines += ["", f"Real-time closed-loop flights ({args.flight}, speed 1.0, simnano + the simulated drone + "
                  "the ground station with its vision on this machine), one per anti-aliasing option of the camera:",
                  "", "| camera | outcome | flight s | frames decoded by the ground station | "
                  "delivered fps (of 30) | >= 29 fps | rendered fps | captures skipped | render / encode ms a frame | "
                  "frame-timing error per trigger, ms | all within 33 ms |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for label, f in flights.items():
            errs = f["frame_errors_ms"]
            within = "yes" if errs and len(errs) == f["triggers"] and all(abs(e) <= FRAME_PERIOD_MS for e in errs) \
                else "no"
            err = ", ".join(f"{e:+.0f}" for e in errs) or "-"
            if len(errs) < f["triggers"]:
                err += f" ({f['triggers'] - len(errs)} of {f['triggers']} triggers without a frame)"
            lines.append(f"| {label} | {f['outcome']} | {f['wall']:.0f} | {f['decoded']} | {f['fps']:.1f} | "
                         f"{'yes' if f['fps'] >= TARGET_FPS else 'no'} | "
                         f"{f['rendered_fps']:.1f} | {f['skipped']} | {f['stages']['render']:.1f} / "
                         f"{f['stages']['encode']:.1f} | {err} | {within} |")
        kinds = sorted({k for f in flights.values() for k in f["cpu"]})
        if kinds:
            lines += ["", "CPU per second of flight (1.00 = one core of the " f"{os.cpu_count()}):", "",
                      "| camera | " + " | ".join(kinds) + " | total |", "| --- |" + " --- |" * (len(kinds) + 1)]
            for label, f in flights.items():
                lines.append(f"| {label} | " + " | ".join(f"{f['cpu'].get(k, 0.0):.2f}" for k in kinds)
                             + f" | {sum(f['cpu'].values()):.2f} |")
    lines += ["", "Timings depend on the machine's load: re-run on a quiet machine for the figures that count."]
    text = "\n".join(lines)
    print(text)
    record("simdrone", ("python -m hilrig.bench simdrone " + " ".join(argv or [])).strip(), text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
