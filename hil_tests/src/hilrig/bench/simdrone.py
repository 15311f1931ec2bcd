"""Benchmark of the simulated AR.Drone 2.0's camera: the OpenGL renderer against the former ray caster.

``python -m hilrig.bench simdrone [--frames 40] [--seconds 6] [--flight SCENARIO | --no-flight]``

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
- a real-time closed-loop flight (speed 1.0: simnano, the simulated drone and the ground station's
  runner with its vision) with each renderer: frames the ground station decoded per second of flight.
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


def _pct(values, q):
    values = sorted(values)
    return values[min(len(values) - 1, int(q * len(values)))]


def _timed(fn, n):
    """(wall ms list, CPU ms list) of ``n`` calls of ``fn(i)``."""
    wall, cpu = [], []
    for i in range(n):
        w0, c0 = time.perf_counter(), time.process_time()
        fn(i)
        wall.append(1000 * (time.perf_counter() - w0))
        cpu.append(1000 * (time.process_time() - c0))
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

    rows.append(("new: GL, as the simulated drone renders (trilinear, MSAA 4x, no depth/labels)",
                 *_timed(sim_gl, frames)))
    rows.append(("old: numpy ray caster (hilrig.world.raycast)",
                 *_timed(lambda i: raycast(sc.world, step(i)), frames)))
    rows.append(("new: GL, full quality (16x anisotropic, MSAA 4x, depth and labels)",
                 *_timed(lambda i: render(sc.world, step(i)), frames)))
    degraded = Camera.degraded()
    moving = Motion(vx=0.3, pitch_rate_deg_s=5.0)
    rows.append(("new: GL, degraded camera flying at 0.3 m/s (4 sub-frames, 12 shutter bands, distortion)",
                 *_timed(lambda i: render(sc.world, step(i), degraded, motion=moving, anisotropy=1.0, truth=False),
                         max(4, frames // 4))))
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
    time.sleep(seconds)
    stats = sim.stats()
    sim_t = sim.t
    sim.stop()
    sock.close()
    reader.join(timeout=5)
    lat = [1000 * a for a in arrivals[3:]] or [float("nan")]
    return {"stats": stats, "fps": stats["frames_rendered"] / sim_t, "latency": lat}


def flight(scenario: str, renderer: str) -> dict:
    """One real-time closed-loop flight; frames the ground station decoded per second of flight."""
    from hilrig.closedloop import fly

    seen = {}

    def hook(runner, rig):
        seen["runner"], seen["rig"] = runner, rig
        seen["t0"] = time.monotonic()
        seen["decoded0"] = runner.drone.stats.get("video_decoded", 0)

    with tempfile.TemporaryDirectory(prefix="bench-simdrone-") as tmp:
        result = fly(scenario, os.path.join(tmp, "flight"), speed=1.0, max_seconds=150.0,
                     drone_options={"renderer": renderer}, on_runner=hook)
        wall = time.monotonic() - seen["t0"]
        decoded = seen["runner"].drone.stats.get("video_decoded", 0) - seen["decoded0"]
        sim_stats = seen["rig"].drone.stats()
    frames = result.checks.get("frames", [])
    return {"outcome": result.checks.get("outcome"), "wall": wall, "decoded": decoded, "fps": decoded / wall,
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
        for r in RENDERERS:
            print(f"real-time closed-loop flight, {r} ...", flush=True)
            flights[r] = flight(args.flight, r)

    lines = [
        f"Scenario {args.scenario}, 640x360 rendered, 640x368 encoded; OpenGL: {info.get('renderer')} "
        f"(GL {info.get('version')}); load average {load0:.1f} at the start, {os.getloadavg()[0]:.1f} at the end, "
        f"on {os.cpu_count()} CPUs. CPU = all threads of the process (llvmpipe's rasteriser threads too).",
        "",
        "| one frame | wall mean ms | wall p95 ms | CPU mean ms | frames/s (1000 / wall mean) |",
        "| --- | --- | --- | --- | --- |",
    ]
    for label, wall, cpu in rows:
        lines.append(f"| {label} | {statistics.mean(wall):.1f} | {_pct(wall, 0.95):.1f} | {statistics.mean(cpu):.1f} "
                     f"| {1000 / statistics.mean(wall):.1f} |")
    gl_wall = statistics.mean(rows[0][1])
    rc_wall = statistics.mean(rows[1][1])
    lines += ["", f"The simulated drone's render: x{rc_wall / gl_wall:.1f} faster than the ray caster (wall, same run).",
              "", f"Lockstep: {steps['no video']:.0f} simulated s per wall s without video, {steps['gl']:.2f} with "
              f"the GL camera, {steps['raycast']:.2f} with the ray caster (x{steps['gl'] / steps['raycast']:.1f}).",
              "", "| real-time run, one raw video client | frames rendered | captures skipped | fps reached (of 30) | "
              "render ms (GL draw + read-back) | encode ms | PaVE ms | latency median / p95 / max ms (400 configured) |",
              "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r, run in runs.items():
        st, lat = run["stats"], run["latency"]
        sm = st["stage_ms_mean"]
        gl_part = f" ({sm['gl_draw']:.1f} + {sm['gl_readback']:.1f})" if r == "gl" else ""
        lines.append(f"| {r} ({args.seconds:g} s) | {st['frames_rendered']} | {st['frames_skipped']} | {run['fps']:.1f} | "
                     f"{sm['render']:.1f}{gl_part} | {sm['encode']:.1f} | {sm['pave']:.2f} | "
                     f"{statistics.median(lat):.0f} / {_pct(lat, 0.95):.0f} / {max(lat):.0f} |")
    if flights:
        lines += ["", f"Real-time closed-loop flights ({args.flight}, speed 1.0, the ground station's vision running):",
                  "", "| renderer | outcome | flight s | frames decoded by the ground station | delivered fps (of 30) | "
                  "rendered fps | captures skipped | render / encode ms a frame | frame-timing error ms (max) |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for r, f in flights.items():
            errs = f["frame_errors_ms"]
            err = f"{max(abs(e) for e in errs):.0f}" if errs else "-"
            lines.append(f"| {r} | {f['outcome']} | {f['wall']:.0f} | {f['decoded']} | {f['fps']:.1f} | "
                         f"{f['rendered_fps']:.1f} | {f['skipped']} | {f['stages']['render']:.1f} / "
                         f"{f['stages']['encode']:.1f} | {err} |")
    lines += ["", "Timings depend on the machine's load: re-run on a quiet machine for the figures that count."]
    text = "\n".join(lines)
    print(text)
    record("simdrone", ("python -m hilrig.bench simdrone " + " ".join(argv or [])).strip(), text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
