"""``ardrone-sim``: the simulated AR.Drone 2.0 as a process of its own.

Ctrl-C or SIGTERM stops it: sockets closed, threads joined, exit status 0. A bad value (a scenario
that does not load, an address in use) is one line and exit status 1; a malformed command line is
argparse's usage error, status 2. ``-q`` prints only errors (no event lines), ``-v``/``-vv`` adds
the log's information and debugging lines (stderr, wall-clock time on each).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading

from groundstation.errors import GroundStationError


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="ardrone-sim",
        description="Simulated Parrot AR.Drone 2.0: navdata 5554/udp, video 5555/tcp (H.264 in PaVE), "
                    "AT commands 5556/udp, on ADDRESS.",
    )
    p.add_argument("--address", default="127.0.0.1", help="IPv4 address to listen on (default 127.0.0.1; "
                   "tests use other 127.0.0.x addresses to run several drones side by side)")
    p.add_argument("--scenario", metavar="FILE_OR_NAME", help="a scenario JSON file or a catalogue name "
                   "(hilrig.world; default: the empty room)")
    p.add_argument("--latency-ms", type=float, default=400.0, help="video latency: a frame is sent this long "
                   "after its capture (default 400, as measured in the paper)")
    p.add_argument("--fps", type=int, default=30, help="camera frames per second (default 30)")
    p.add_argument("--gop", type=int, default=15, help="an IDR frame every GOP frames (default 15)")
    p.add_argument("--drop-rate", type=float, default=0.0, help="probability that a frame is lost (with the "
                   "rest of its GOP, as the drone resumes at the next IDR; default 0)")
    p.add_argument("--lidar-udp", type=int, metavar="PORT", help="send the true LIDAR distance (ASCII cm) to "
                   "127.0.0.1:PORT, the simulated Nano's --live-udp")
    p.add_argument("--lidar-rate", type=float, default=200.0, help="LIDAR datagrams per second (default 200)")
    clock = p.add_mutually_exclusive_group()
    clock.add_argument("--realtime", action="store_true", help="simulated time runs with the wall clock (default)")
    clock.add_argument("--speed", type=float, default=1.0, help="simulated seconds per wall second (default 1.0)")
    p.add_argument("--log", metavar="FILE", help="write the pose (50 Hz) and events to FILE (.csv or .jsonl)")
    p.add_argument("--takeoff-alt", type=float, metavar="M", help="height a take-off climbs to (default: the "
                   "scenario's start height, else 1.0 m)")
    p.add_argument("--start-flying", action="store_true", help="start hovering at the start pose instead of landed")
    p.add_argument("--no-video", action="store_true", help="serve no video (saves the CPU of rendering)")
    p.add_argument("--camera-flaws", action="store_true", help="give the video the AR.Drone 2.0 camera's flaws: "
                   "lens distortion, vignetting, motion blur, rolling shutter, auto-exposure, sensor noise "
                   "(costs about four renders a frame; docs/simulator.md)")
    p.add_argument("--no-msaa", action="store_true", help="render the camera with one sample per pixel "
                   "(about a third of the CPU on a machine without GPU; silhouettes then alias)")
    p.add_argument("--seed", type=int, default=0, help="seed of the frame drops")
    from groundstation.logsetup import add_verbosity_options

    add_verbosity_options(p)   # -q/--quiet: print only errors (as before); -v: log lines too
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from groundstation.logsetup import configure

    configure(args.verbose, args.quiet)
    # Handlers first: a signal that comes while the simulator starts must still stop it cleanly.
    stopping = threading.Event()

    def on_signal(signum, frame):
        stopping.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}

    def on_event(event: dict) -> None:
        if not args.quiet:
            print("ardrone-sim: " + json.dumps(event, sort_keys=False), flush=True)

    try:
        # Imported here so that --help is instant (PyAV and the renderer take a while to load).
        from .sim import SimConfig, SimDrone

        config = SimConfig(
            address=args.address, scenario=args.scenario, latency_ms=args.latency_ms, fps=args.fps,
            gop=args.gop, drop_rate=args.drop_rate, lidar_udp=args.lidar_udp, lidar_rate_hz=args.lidar_rate,
            speed=1.0 if args.realtime else args.speed, video=not args.no_video, log_path=args.log, seed=args.seed,
            takeoff_altitude_m=args.takeoff_alt, start_flying=args.start_flying, camera_flaws=args.camera_flaws,
            msaa=not args.no_msaa,
        )
        drone = SimDrone(config, on_event=on_event)
        drone.start()
    except (GroundStationError, ValueError, OSError) as exc:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        print(f"ardrone-sim: error: {exc}", file=sys.stderr)
        return 1

    try:
        while not stopping.wait(0.5):
            if drone.wait(0):  # it stopped itself (a failed render thread)
                break
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        drone.stop()
        if not args.quiet:
            print("ardrone-sim: stopped " + json.dumps(drone.stats()), flush=True)
    if drone.failure:
        print(f"ardrone-sim: error: {drone.failure}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
