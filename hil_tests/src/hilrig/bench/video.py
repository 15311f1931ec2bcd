"""Video benchmark: ingest throughput against plain decoding, render-to-decoded latency, frame choice.

``python -m hilrig.bench video [--frames N] [--seconds S] [--no-sim]``

1. Throughput. The same H.264 access units are (a) decoded alone with a bare PyAV codec context
   (the baseline) and (b) ingested by ``groundstation.drone.video.VideoPipeline``: the PaVE byte
   stream in 1460-byte TCP-sized reads, framing, the decoder thread, the ring buffer. Two streams:
   the real AR.Drone 2.0 capture (tests' pave.bin, its IDR-started GOP repeated) and a 640x360
   libx264 stream with an IDR every 15 frames. Best of ``--repeat`` runs each, alternated.
2. Latency. A local encoder (image ready -> libx264 -> PaVE -> TCP on 127.0.0.1) paced at 30 fps,
   with 0 and 400 ms of added delay, into ``VideoClient``: render-to-decoded latency per frame, and
   the error of ``frame_for`` (the frame chosen for random trigger times) against the known capture
   times, next to the error of taking the newest frame.
3. The simulated drone (``hilrig.ardrone``, when importable): ``ARDrone`` connected to it; decoded
   frame rate, decode errors, render-to-decoded latency and the selection error.
"""

from __future__ import annotations

import os

# Nothing here uses BLAS, but numpy's OpenBLAS threads spin for a while after numpy's import-time
# check, and their CPU time would be counted against whichever mode runs then (set before numpy).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import pathlib
import socket
import statistics
import threading
import time
from fractions import Fraction

import av
import numpy as np

from groundstation.drone.client import match_frame
from groundstation.drone.framesync import FrameSelector
from groundstation.drone.pave import pack_header, split_stream
from groundstation.drone.video import FrameBuffer, VideoClient, VideoPipeline, decode_file
from groundstation.errors import VideoError

from . import record

CAPTURE = pathlib.Path(__file__).resolve().parents[4] / "groundstation" / "tests" / "data" / "ardrone" / "pave.bin"
FPS = 30
CHUNK = 1460


# -- streams ---------------------------------------------------------------------------------------
def capture_units(count: int) -> list[tuple[bytes, int]]:
    """(payload, frame_type) of the real capture's IDR-started GOP, repeated to ``count`` frames."""
    frames, _ = split_stream(CAPTURE.read_bytes())
    return [(frames[k % len(frames)].payload, frames[k % len(frames)].frame_type) for k in range(count)]


class Scene:
    """A cheap moving picture (textured background, a sliding box): the cost is the codec's, not ours."""

    def __init__(self, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        small = rng.integers(0, 255, (45, 80, 3), dtype=np.uint8)
        self.background = np.kron(small, np.ones((8, 8, 1), dtype=np.uint8))  # 360 x 640
        yy, xx = np.mgrid[0:360, 0:640]
        self.background = ((self.background.astype(np.int32) + (xx // 3)[..., None]) // 2).astype(np.uint8)

    def image(self, k: int) -> np.ndarray:
        img = np.roll(self.background, 2 * k, axis=1)
        x = 100 + (7 * k) % 400
        img[120:240, x:x + 90] = (30, 200, 240)
        return img


def make_encoder():
    enc = av.CodecContext.create("libx264", "w")
    enc.width, enc.height, enc.pix_fmt = 640, 360, "yuv420p"
    enc.time_base, enc.framerate = Fraction(1, FPS), Fraction(FPS, 1)
    enc.gop_size, enc.max_b_frames, enc.bit_rate = 15, 0, 1_500_000
    enc.options = {"tune": "zerolatency", "preset": "veryfast", "profile": "baseline"}
    return enc


def encode(enc, image: np.ndarray, k: int) -> list[tuple[bytes, int]]:
    frame = av.VideoFrame.from_ndarray(image, format="bgr24")
    frame.pts = k
    return [(bytes(p), 1 if p.is_keyframe else 3) for p in enc.encode(frame)]


def x264_units(count: int) -> list[tuple[bytes, int]]:
    enc, scene, units = make_encoder(), Scene(), []
    for k in range(count):
        units += encode(enc, scene.image(k), k)
    return units


# Between complete frames in the "junk" stream, in turn: zeros, a torn signature, a signature
# followed by nonsense, a few other bytes. Each costs the parser a resync and a search of the frame.
JUNK = (b"\x00" * 5, b"PaV", b"PaVE" + bytes(12), b"\x17\x42\xff")


def pave_stream(units, *, header_size: int = 64, junk: bool = False) -> bytes:
    return b"".join(pack_header(len(p), 1000 + k, 5000 + round(k * 1000 / FPS), t, header_size=header_size) + p
                    + (JUNK[k % len(JUNK)] if junk else b"") for k, (p, t) in enumerate(units))


# -- 1. throughput ----------------------------------------------------------------------------------
def run_decode_alone(units) -> float:
    ctx = av.CodecContext.create("h264", "r")
    ctx.thread_count = 1  # as the pipeline's decoder (H264Decoder), so that only the pipeline differs
    t0, c0 = time.perf_counter(), time.process_time()
    n = 0
    for payload, _ in units:
        n += len(ctx.decode(av.Packet(payload)))
    elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
    if n != len(units):
        raise VideoError(f"baseline decoded {n} of {len(units)} frames")
    return n / elapsed, n / cpu


def run_feed(stream: bytes, expected: int) -> tuple[float, float]:
    """``VideoPipeline`` fed in 1460-byte reads (one TCP segment each: the most calls per frame)."""
    buffer = FrameBuffer(capacity=90)
    # The whole stream arrives at once here; a live pipeline would skip a backlog this deep.
    # The clock estimate is fed from every frame, as ARDrone does.
    selector = FrameSelector(0.0)
    pipeline = VideoPipeline(buffer, max_backlog=expected + 1,
                             on_pave=lambda f: selector.observe(f.timestamp_ms, f.arrival)).start()
    try:
        t0, c0 = time.perf_counter(), time.process_time()
        for i in range(0, len(stream), CHUNK):
            pipeline.feed(stream[i:i + CHUNK], time.monotonic())
        if not pipeline.drain(120.0):
            raise VideoError("ingest did not finish")
        elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        pipeline.stop()
    if buffer.total != expected:
        raise VideoError(f"ingest decoded {buffer.total} of {expected} frames ({pipeline.stats})")
    return buffer.total / elapsed, buffer.total / cpu


_SERVER = """
import socket, sys, time
data = open(sys.argv[1], "rb").read()
server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
server.bind(("127.0.0.1", 0))
server.listen(1)
print(server.getsockname()[1], flush=True)
conn, _ = server.accept()
conn.sendall(data)
time.sleep(0.5)  # let the client drain before it sees the close
conn.close()
"""


def run_ingest(stream: bytes, expected: int) -> tuple[float, float]:
    """``VideoClient`` reading the stream from a local TCP server that sends it as fast as it can.

    The server is another process: the kernel's cost of sending is the drone's, not the ingest's,
    and would otherwise be counted in this process's CPU time.
    """
    import subprocess
    import sys
    import tempfile

    with tempfile.NamedTemporaryFile(suffix=".pave") as tmp:
        tmp.write(stream)
        tmp.flush()
        server = subprocess.Popen([sys.executable, "-c", _SERVER, tmp.name], stdout=subprocess.PIPE, text=True)
        try:
            port = int(server.stdout.readline())
            buffer = FrameBuffer(capacity=90)
            # The whole stream arrives at once here; a live pipeline would skip a backlog this deep.
            selector = FrameSelector(0.0)
            pipeline = VideoPipeline(buffer, max_backlog=expected + 1,
                                     on_pave=lambda f: selector.observe(f.timestamp_ms, f.arrival))
            client = VideoClient("127.0.0.1", port, pipeline)
            try:
                t0, c0 = time.perf_counter(), time.process_time()
                client.start()
                deadline = time.monotonic() + 120.0
                while buffer.total < expected:  # polled: a waiter on the buffer would be woken every frame
                    if time.monotonic() > deadline:
                        raise VideoError(f"ingest decoded {buffer.total} of {expected} frames ({pipeline.stats})")
                    time.sleep(0.002)
                elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
            finally:
                client.stop()
        finally:
            server.kill()
            server.wait()
            server.stdout.close()
    return buffer.total / elapsed, buffer.total / cpu


def throughput(units, repeat: int, *, junk: bool = False) -> dict:
    """Best rates of the three modes; the ingest modes must decode every frame (junk or not)."""
    stream = pave_stream(units, junk=junk)
    runs = {"base": [], "feed": [], "tcp": []}
    for _ in range(repeat):
        runs["base"].append(run_decode_alone(units))
        runs["feed"].append(run_feed(stream, len(units)))
        runs["tcp"].append(run_ingest(stream, len(units)))
    best = {f"{mode}{suffix}": max(r[i] for r in runs[mode]) for mode in runs for i, suffix in ((0, ""), (1, "_cpu"))}
    ratios = {f"ratio_{mode}{suffix}": best[mode + suffix] / best["base" + suffix]
              for mode in ("feed", "tcp") for suffix in ("", "_cpu")}
    return {"frames": len(units), "runs": runs, **best, **ratios, "mbit": len(stream) * 8 / 1e6}


def image_cost(stream: bytes) -> dict:
    """Milliseconds for ``frame.image``: a held picture (BGR conversion) vs a released one (re-decoding)."""
    frames, _ = decode_file(stream)
    released = [f for f in frames if not f.is_hot][:60]
    hot = [f for f in frames if f.is_hot]
    t0 = time.perf_counter()
    for f in released:
        f.image
    redecode = (time.perf_counter() - t0) / max(1, len(released))
    t0 = time.perf_counter()
    for f in hot:
        f.image
    convert = (time.perf_counter() - t0) / max(1, len(hot))
    return {"redecode_ms": redecode * 1000, "convert_ms": convert * 1000, "n": len(released)}


# -- 2. latency through a local encoder and TCP --------------------------------------------------
class LocalDrone:
    """Image -> libx264 -> PaVE -> TCP, paced at 30 fps; ``delay`` holds each frame back like a drone."""

    def __init__(self, seconds: float, delay: float) -> None:
        self.seconds, self.delay = seconds, delay
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(1)
        self.port = self.sock.getsockname()[1]
        self.ready = {}    # frame number -> monotonic time the image was ready (the "capture")
        self.done = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def run(self) -> None:
        conn, _ = self.sock.accept()
        enc, scene = make_encoder(), Scene(1)
        pending = []  # (send_at, bytes)
        start = time.monotonic()
        k = 0
        with conn:
            while time.monotonic() - start < self.seconds or pending:
                due = start + k / FPS
                if time.monotonic() - start < self.seconds and time.monotonic() >= due:
                    image = scene.image(k)
                    ready = time.monotonic()
                    number = 1000 + k
                    self.ready[number] = ready
                    stamp = round((ready - start) * 1000)  # the "drone clock" starts at its boot
                    for payload, ftype in encode(enc, image, k):
                        pending.append((ready + self.delay,
                                        pack_header(len(payload), number, stamp, ftype) + payload))
                    k += 1
                while pending and pending[0][0] <= time.monotonic():
                    conn.sendall(pending.pop(0)[1])
                next_event = min([start + k / FPS] + [p[0] for p in pending[:1]])
                time.sleep(max(0.0, min(0.005, next_event - time.monotonic())))
        self.done.set()
        self.sock.close()


def percentile(values, q):
    return float(np.percentile(np.asarray(values), q)) if len(values) else float("nan")


def latency_run(seconds: float, delay: float, *, triggers: int = 40, seed: int = 0) -> dict:
    drone = LocalDrone(seconds, delay)
    buffer = FrameBuffer(capacity=int(FPS * 4))
    selector = FrameSelector(0.0)
    pipeline = VideoPipeline(buffer, on_pave=lambda f: selector.observe(f.timestamp_ms, f.arrival))
    client = VideoClient("127.0.0.1", drone.port, pipeline).start()
    all_frames: list = []
    rng = np.random.default_rng(seed)
    errors, newest_errors = [], []
    try:
        # Calibrate the stream latency as a user would against the simulator: the smallest
        # arrival - capture over the first two seconds.
        buffer.wait_total(FPS * 2, 10.0)
        sample = [f for f in buffer.snapshot()]
        selector.latency = max(0.0, min(f.arrival - drone.ready[f.frame_number] for f in sample))
        end = time.monotonic() + seconds - 3.0
        while time.monotonic() < end - delay - 0.3:
            time.sleep(float(rng.uniform(0.05, 0.25)))
            trigger = time.monotonic()
            newest = buffer.latest()
            match = match_frame(buffer, selector, trigger, timeout=delay + 1.0, max_error=1.0)
            errors.append(drone.ready[match.frame.frame_number] - trigger)
            newest_errors.append(drone.ready[newest.frame_number] - trigger)
            if len(errors) >= triggers:
                break
        drone.done.wait(seconds + 5)
        pipeline.drain(5.0)
        all_frames = [f for f in buffer.snapshot()]
        total = buffer.total
    finally:
        client.stop()
    decode_latency = [f.decoded_at - drone.ready[f.frame_number] for f in all_frames]
    return {"delay": delay, "frames": total, "sent": len(drone.ready), "latency": decode_latency,
            "errors": errors, "newest": newest_errors, "calibrated": selector.latency,
            "decode_errors": pipeline.stats["decode_errors"]}


# -- 3. the simulated drone ------------------------------------------------------------------------
def sim_run(seconds: float) -> dict:
    from groundstation.drone import ARDrone
    from hilrig.ardrone.sim import SimConfig, SimDrone
    from hilrig.ardrone.testing import free_address

    address = free_address(prefix="127.0.7.")
    config = SimConfig(address=address, latency_ms=400.0)
    sim = SimDrone(config)
    before = time.monotonic()
    sim.start()
    after = time.monotonic()
    try:
        with ARDrone(address, video_latency=0.4, connect_timeout=10.0) as drone:
            drone.wait_frame(timeout=15.0)
            t0, n0 = time.monotonic(), drone.video.total
            time.sleep(seconds)
            t1, n1 = time.monotonic(), drone.video.total
            frames = drone.video.snapshot()
            # The simulator's own mapping of a PaVE timestamp to time.monotonic (real-time mode).
            captured = sim.pave_to_monotonic
            latency = [f.decoded_at - captured(f.timestamp_ms) for f in frames]
            arrival = [f.arrival - captured(f.timestamp_ms) for f in frames]
            errors = []
            for back in np.linspace(0.5, 2.0, 20):
                trigger = time.monotonic() - back
                match = drone.frame_for(trigger, max_error=1.0)
                errors.append(captured(match.frame.timestamp_ms) - trigger)
            stats = drone.stats
    finally:
        sim.stop()
    period = statistics.median(np.diff([f.timestamp_ms for f in frames])) / 1000.0 if len(frames) > 1 else float("nan")
    return {"fps": (n1 - n0) / (t1 - t0), "period": period, "latency": latency, "arrival": arrival, "errors": errors,
            "uncertainty": after - before, "decode_errors": stats.get("video_decode_errors", 0),
            "address": address}


# -- report ----------------------------------------------------------------------------------------
def ms(values, q=None):
    if not len(values):
        return "n/a"
    if q is None:
        return f"{statistics.median(values) * 1000:.1f}"
    return f"{percentile(values, q) * 1000:.1f}"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hilrig.bench video", description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=600, help="frames per throughput run (default %(default)s)")
    parser.add_argument("--repeat", type=int, default=11, help="throughput runs per mode (default %(default)s)")
    parser.add_argument("--seconds", type=float, default=20.0, help="length of each latency run (default %(default)s)")
    parser.add_argument("--no-sim", action="store_true", help="skip the simulated drone")
    args = parser.parse_args(argv)
    command = "python -m hilrig.bench video" + (" " + " ".join(argv) if argv else "")

    lines = []
    print("throughput: decoding alone vs ingest (PaVE parse + decoder thread + ring buffer)")
    results = {}
    for name, units, junk in (("real AR.Drone 2.0 capture (pave.bin GOP, repeated)", capture_units(args.frames), False),
                              ("the same, 3-16 junk bytes after every frame", capture_units(args.frames), True),
                              ("libx264 640x360, IDR every 15", x264_units(args.frames), False)):
        r = throughput(units, args.repeat, junk=junk)
        results[name] = r
        print(f"  {name}: decode alone {r['base']:.0f} fps ({r['base_cpu']:.0f} per CPU s); ingest 1460-byte reads "
              f"{r['feed']:.0f} ({r['feed_cpu']:.0f}), ratio {r['ratio_feed']:.2f} ({r['ratio_feed_cpu']:.2f} per CPU s); "
              f"VideoClient over TCP {r['tcp']:.0f} ({r['tcp_cpu']:.0f}), ratio {r['ratio_tcp']:.2f} "
              f"({r['ratio_tcp_cpu']:.2f})")
    lines += ["## Throughput: ingest vs decoding alone", "",
              "Same access units, same decoder settings (one thread, no FFmpeg worker threads), decoded in full by both. Baseline: a bare "
              "`av.CodecContext` decoding the payloads in a loop. Ingest: the PaVE byte stream through "
              "`VideoPipeline` (framing in the feeding thread, decoding on its own thread, the 90-frame ring "
              "buffer, each frame's picture held while it is among the newest 2, and the clock-offset estimate "
              "fed from every frame as `ARDrone` does), fed in 1460-byte reads; and the same through "
              "`VideoClient` from a local TCP server in another process (adds the socket reads; the sending "
              "is the drone's cost, not counted). BGR conversion happens only when a frame's `.image` is "
              "read, so it is in neither figure. numpy's OpenBLAS threads are limited to one (nothing here "
              "uses BLAS; their idle spinning would otherwise be counted against whichever mode runs). "
              f"Best of {args.repeat} alternated runs. Frames per wall-clock second, and in brackets frames per "
              "CPU second of the whole process (all threads): on this shared 2-core machine the wall clock "
              "mostly measures the other users, the CPU time is steady. The junk row checks that garbage "
              "between complete frames loses no frame (every ingest run must decode all of them) and what "
              "the resync after each frame costs.", "",
              "| stream | frames | decode alone | ingest, 1460-byte reads | ratio (target >= 0.9) | "
              "VideoClient over TCP | ratio |",
              "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for name, r in results.items():
        lines.append(f"| {name} | {r['frames']} | {r['base']:.0f} ({r['base_cpu']:.0f}) | {r['feed']:.0f} "
                     f"({r['feed_cpu']:.0f}) | {r['ratio_feed']:.2f} ({r['ratio_feed_cpu']:.2f}) | {r['tcp']:.0f} "
                     f"({r['tcp_cpu']:.0f}) | {r['ratio_tcp']:.2f} ({r['ratio_tcp_cpu']:.2f}) |")

    cost = image_cost(pave_stream(capture_units(90)))
    print(f"  frame.image: held picture {cost['convert_ms']:.1f} ms (BGR conversion), released picture "
          f"{cost['redecode_ms']:.1f} ms (decoded again from its key frame; mean over {cost['n']} frames)")
    lines += ["", f"`frame.image` on the real capture: {cost['convert_ms']:.1f} ms for a frame whose picture is "
              f"held (BGR conversion and crop), {cost['redecode_ms']:.1f} ms on average for an older one "
              f"(decoded again from its key frame, then converted; mean over {cost['n']} frames at all GOP "
              "positions). The frame chosen for a trigger is normally still held."]

    print("latency: local encoder -> PaVE -> TCP -> VideoClient, 30 fps")
    lines += ["", "## Latency: local encoder -> PaVE -> TCP 127.0.0.1 -> VideoClient (30 fps)", "",
              "Image ready (the \"capture\") -> libx264 (veryfast, zerolatency, baseline) -> PaVE -> held back by "
              "the added delay -> TCP -> framing -> decoded. The stream latency given to the frame selector is "
              "calibrated as the smallest arrival - capture over the first 2 s. Trigger error = capture time of "
              "the frame chosen by `frame_for` minus the trigger time; \"newest\" = the newest decoded frame at "
              "the trigger (what the paper used).", "",
              "| added delay | frames sent / decoded | render->decoded median / p95 / max (ms) | calibrated latency (ms) "
              "| frame_for error median abs / max abs (ms) | newest-frame error median (ms) |",
              "| ---: | ---: | ---: | ---: | ---: | ---: |"]
    for delay in (0.0, 0.4):
        r = latency_run(args.seconds, delay)
        abs_err = [abs(e) for e in r["errors"]]
        print(f"  delay {delay * 1000:.0f} ms: render->decoded median {ms(r['latency'])} ms, p95 "
              f"{ms(r['latency'], 95)} ms; frame_for |error| median {ms(abs_err)} ms, max "
              f"{max(abs_err) * 1000:.1f} ms over {len(abs_err)} triggers; newest-frame error "
              f"{ms(r['newest'])} ms")
        lines.append(f"| {delay * 1000:.0f} ms | {r['sent']} / {r['frames']} | {ms(r['latency'])} / "
                     f"{ms(r['latency'], 95)} / {max(r['latency']) * 1000:.1f} | {r['calibrated'] * 1000:.1f} | "
                     f"{ms(abs_err)} / {max(abs_err) * 1000:.1f} ({len(abs_err)} triggers) | {ms(r['newest'])} |")

    lines += ["", "## The simulated drone (hilrig.ardrone, 400 ms latency)", ""]
    if args.no_sim:
        lines.append("Skipped (--no-sim).")
    else:
        try:
            r = sim_run(min(args.seconds, 8.0))
        except Exception as exc:  # the simulator is another part of the rig; report, don't crash
            print(f"  simulator unavailable: {type(exc).__name__}: {exc}")
            lines.append(f"Not measured: the simulator could not be used ({type(exc).__name__}: {exc}).")
        else:
            abs_err = [abs(e) for e in r["errors"]]
            print(f"  sim at {r['address']}: {r['fps']:.1f} decoded fps, render->arrival median {ms(r['arrival'])} ms, "
                  f"render->decoded median {ms(r['latency'])} ms p95 {ms(r['latency'], 95)} ms; frame_for |error| "
                  f"median {ms(abs_err)} ms max {max(abs_err) * 1000:.1f} ms ("
                  f"{r['uncertainty'] * 1000:.1f} ms start(); frame period {r['period'] * 1000:.0f} ms)")
            lines += ["`ARDrone` connected to an in-process `SimDrone` (default configuration, 400 ms latency). "
                      "Render time on this clock = `SimDrone.pave_to_monotonic(timestamp_ms)`, the simulator's "
                      "own mapping of its clock (PaVE timestamps are simulated ms) onto `time.monotonic` "
                      f"(`SimDrone.start()` took {r['uncertainty'] * 1000:.1f} ms). This ground truth "
                      "assumes the simulator's clock keeps pace with the wall clock; when the shared machine is "
                      "busy the simulator renders fewer frames (see the frame period) and may lag, and both "
                      "show up as frame_for error here.", "",
                      "| decoded fps | frame period (ms) | render->arrival median (ms) | render->decoded median / p95 "
                      "(ms) | frame_for error median abs / max abs (ms) | decode errors |",
                      "| ---: | ---: | ---: | ---: | ---: | ---: |",
                      f"| {r['fps']:.1f} | {r['period'] * 1000:.0f} | {ms(r['arrival'])} | {ms(r['latency'])} / "
                      f"{ms(r['latency'], 95)} | {ms(abs_err)} / {max(abs_err) * 1000:.1f} | {r['decode_errors']} |"]
    path = record("video", command, "\n".join(lines))
    print(f"written to {path}")
    return 0
