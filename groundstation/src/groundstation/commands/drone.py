"""``groundstation drone status`` and ``groundstation video``: the AR.Drone 2.0 from the command line."""

from __future__ import annotations

import json
import pathlib
import sys
import time

from ..errors import DroneError, VideoError

DEFAULT_ADDRESS = "192.168.1.1"


def register(subparsers) -> None:
    drone = subparsers.add_parser("drone", help="talk to an AR.Drone 2.0 (or the simulator)")
    drone_sub = drone.add_subparsers(dest="drone_command", metavar="ACTION")
    status = drone_sub.add_parser("status", help="print one navdata packet: state, battery, attitude")
    status.add_argument("--address", default=DEFAULT_ADDRESS, help="the drone's address (default %(default)s)")
    status.add_argument("--timeout", type=float, default=3.0, metavar="S",
                        help="seconds to wait for navdata (default %(default)s)")
    status.add_argument("--json", action="store_true",
                        help="print one JSON object (with the wall-clock time of the packet)")
    status.set_defaults(func=_status)
    drone.set_defaults(func=lambda args: _usage(drone))

    video = subparsers.add_parser(
        "video", help="decode a recorded PaVE stream to PNG frames, or record the drone's stream",
        description="groundstation video FILE.bin --out DIR  |  groundstation video --address A --record FILE")
    video.add_argument("file", nargs="?", help="recorded PaVE/H.264 stream (TCP 5555 bytes)")
    video.add_argument("--out", metavar="DIR", help="folder for the PNG frames (with FILE)")
    video.add_argument("--address", help="record from the drone at this address instead")
    video.add_argument("--record", metavar="FILE", help="file to write the raw stream to (with --address)")
    video.add_argument("--seconds", type=float, default=10.0, metavar="S",
                       help="recording length (default %(default)s)")
    video.set_defaults(func=_video)


def _usage(parser) -> int:
    parser.print_help(sys.stderr)
    return 2


def _status(args) -> int:
    from ..drone import at
    from ..drone.client import check_address, check_seconds
    from ..drone.navdata import ControlState
    from ..drone.navdata_client import NavdataClient
    from ..drone.sender import UdpCommandTransport

    # Passive on purpose: no AT*REF or AT*PCMD, which would take over (and land) a drone that
    # another ground station is flying. Only the navdata_demo configuration is sent, and only when
    # the drone is still in bootstrap mode.
    args.address = check_address(args.address, "--address")
    args.timeout = check_seconds(args.timeout, "--timeout")
    transport = UdpCommandTransport(args.address)
    sequencer = at.Sequencer()

    def send(*builders):
        for datagram in at.pack_datagrams([tuple(b(sequencer.next()) for b in builders)]):
            transport.send(datagram)

    client = NavdataClient(args.address, send_commands=send)
    client.start()
    try:
        nav = client.wait(timeout=args.timeout)
        if nav is None:
            extra = f"; last bad packet: {client.last_error}" if client.last_error else ""
            raise DroneError(f"no navdata from {args.address}:5554 within {args.timeout:g} s{extra}")
        if nav.demo is None:
            ticket = client.handshake.request("general:navdata_demo", "TRUE")
            nav = client.wait(lambda n: n.demo is not None and client.handshake.is_done(ticket),
                              timeout=args.timeout) or client.latest
    finally:
        client.stop()
        transport.close()
    if args.json:
        print(json.dumps(status_json(args.address, nav)))
        return 0
    print(f"address      {args.address}")
    print(f"sequence     {nav.sequence}")
    print(f"state        0x{int(nav.state):08x} {' '.join(nav.state_names)}")
    if nav.demo is None:
        print("navdata      bootstrap only: the drone did not acknowledge general:navdata_demo")
    else:
        d = nav.demo
        control = d.control_state
        print(f"control      {control.name if isinstance(control, ControlState) else control}")
        print(f"battery      {d.battery_percent} %")
        print(f"attitude     pitch {d.theta_deg:+.2f} deg  roll {d.phi_deg:+.2f} deg  yaw {d.psi_deg:+.2f} deg")
        print(f"altitude     {d.altitude_m:.3f} m")
        print(f"velocity     vx {d.vx:+.3f}  vy {d.vy:+.3f}  vz {d.vz:+.3f} m/s")
    return 0


def status_json(address: str, nav) -> dict:
    """One navdata packet as a JSON-able dict: what ``drone status`` prints, plus the wall-clock time."""
    from ..drone.navdata import ControlState
    from ..logsetup import stamps

    out = {"address": address, "sequence": nav.sequence, "state": int(nav.state), "state_names": list(nav.state_names),
           "demo": None, **stamps()}
    d = nav.demo
    if d is not None:
        control = d.control_state
        out["demo"] = {"control": control.name if isinstance(control, ControlState) else control,
                       "battery_percent": d.battery_percent, "pitch_deg": round(d.theta_deg, 3),
                       "roll_deg": round(d.phi_deg, 3), "yaw_deg": round(d.psi_deg, 3),
                       "altitude_m": round(d.altitude_m, 4), "vx": round(d.vx, 4), "vy": round(d.vy, 4),
                       "vz": round(d.vz, 4)}
    return out


def _video(args) -> int:
    from ..drone.client import check_address, check_seconds

    if args.address is not None:
        args.address = check_address(args.address, "--address")
        args.seconds = check_seconds(args.seconds, "--seconds")
        if args.file or args.out:
            raise ValueError("--address: record with --address and --record, or decode FILE with --out, not both")
        if not args.record:
            raise ValueError("--record: give the file to write the drone's stream to")
        return _record(args)
    if not args.file:
        raise ValueError("FILE: give a recorded stream (FILE --out DIR) or --address and --record")
    if not pathlib.Path(args.file).is_file():
        what = "is a folder" if pathlib.Path(args.file).is_dir() else "does not exist"
        raise VideoError(f"cannot read {args.file}: it {what}")
    if not args.out:
        raise ValueError("--out: give the folder for the PNG frames")
    return _decode(pathlib.Path(args.file), pathlib.Path(args.out))


def _decode(path: pathlib.Path, out: pathlib.Path) -> int:
    import cv2

    from ..drone.video import iter_decode

    try:
        data = path.read_bytes()
    except OSError as exc:
        raise VideoError(f"cannot read {path}: {exc.strerror or exc}") from None
    stats: dict = {}
    count, shape = 0, None
    for frame in iter_decode(data, stats):
        if not count:
            try:
                out.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise VideoError(f"--out: cannot create the folder {out}: {exc.strerror or exc}") from None
        target = out / f"frame_{frame.frame_number:08d}.png"
        if not cv2.imwrite(str(target), frame.image):
            raise VideoError(f"cannot write {target}")
        count, shape = count + 1, frame.shape
    if not count:
        raise VideoError(f"{path}: no decodable PaVE/H.264 frame ({stats['garbage_bytes']} bytes of garbage, "
                         f"{stats['skipped_until_key']} frames before a key frame)")
    sizes = ", ".join(f"{size} bytes x{n}" for size, n in sorted(stats["header_sizes"].items()))
    print(f"{path}: {count} frames decoded to {out} ({shape[1]}x{shape[0]}), "
          f"headers {sizes}")
    print(f"skipped before a key frame {stats['skipped_until_key']}, garbage {stats['garbage_bytes']} bytes, "
          f"resyncs {stats['resyncs']}, truncated {stats['truncated']}, decode errors {stats['decode_errors']}, "
          f"unfinished tail {stats['leftover_bytes']} bytes")
    return 0


def _record(args) -> int:
    from ..drone.video import VideoClient

    target = pathlib.Path(args.record)
    try:
        handle = target.open("wb")
    except OSError as exc:
        raise VideoError(f"cannot write {target}: {exc.strerror or exc}") from None
    with handle:
        client = VideoClient(args.address, record=handle).start()
        try:
            if not client.connected.wait(3.0):
                raise DroneError(f"no video connection to {args.address}:5555 within 3 s ({client.last_error})")
            deadline = time.monotonic() + args.seconds
            while time.monotonic() < deadline:
                time.sleep(0.5)
                print(f"\r{client.stats['bytes']} bytes, {client.buffer.total} frames", end="", file=sys.stderr)
            print(file=sys.stderr)
        finally:
            client.stop()
    print(f"{target}: {client.stats['bytes']} bytes, {client.buffer.total} frames decoded, "
          f"{client.stats['connects']} connection(s)")
    return 0
