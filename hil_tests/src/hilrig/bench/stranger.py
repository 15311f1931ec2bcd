"""Benchmark of a stranger's flood on the compiled firmware: what the Nano counts of what it received.

``python -m hilrig.bench stranger [--seconds 6] [--burst 40] [--no-record]``

A second radio writes badly signed SET_MODE PASSIVE frames (21 bytes) back to back to the simulated
Nano's pty, ``--burst`` frames every 0.15 s of Nano time, for ``--seconds``: the UART is busy all the
time. The Nano checks one mac per 100 ms (24 ms of its loop each) and refuses the rest unchecked
(rx_throttled); bytes that arrive while a check blocks the loop and do not fit its 64-byte receive
ring are lost and counted in rx_garbage (``firmware/arduino_nano/src/uart_avr.c``). Printed: frames
sent, HEALTH's counters, the bytes the UART received (simnano's ``down_fed``) and whether every one
of them is in a counted frame or in rx_garbage. Counts in Nano time: the machine's load changes them
little (the bursts' timing against the Nano's clock does).
"""

from __future__ import annotations

import argparse
import os
import secrets
import tempfile

from hilrig.bench import record

FRAME_LEN = 21    # a SET_MODE with its signature block


def flood(seconds: float, burst: int) -> dict:
    """Run the flood; the figures as a dict."""
    from groundstation import protocol as p
    from groundstation.signing import Signer
    from hilrig.nano import Flight, Profile, build

    build()
    profile = Profile().noise(1.0).distance(0, 250).hold(seconds + 12.0)
    stranger = Signer(secrets.token_bytes(32))
    with tempfile.TemporaryDirectory(prefix="bench-stranger-") as work:
        flight = Flight(profile=profile, workdir=work)
        try:
            radio = os.open(flight.sim.port, os.O_WRONLY | os.O_NOCTTY)
            sent = 0
            try:
                while flight.sim.time < 1.0 + seconds:
                    frames = [stranger.encode(p.SetMode(mode=p.OpMode.PASSIVE), seq=(sent + i) % 256)
                              for i in range(burst)]
                    os.write(radio, b"".join(frames))
                    sent += burst
                    flight.run(0.15)
            finally:
                os.close(radio)
            flood_end = flight.sim.time
            fed = None
            for _ in range(10):   # until the radio's backlog is all in and a HEALTH came after it
                flight.run(1.1)
                link = flight.sim.stats()["link"]
                fed, before = link["down_fed"], fed
                if fed == before:
                    break
            health = flight.messages(p.Health)
            h = health[-1]
            during = [m.measure_rate_hz for m in health if 2000 <= m.time_ms <= flood_end * 1000]
        finally:
            flight.close()
    frames_counted = h.rx_bad_signature + h.rx_throttled
    return {"sent": sent, "bad_signature": h.rx_bad_signature, "throttled": h.rx_throttled,
            "rejected": h.rx_rejected, "garbage": h.rx_garbage, "fed": fed, "frames_counted": frames_counted,
            "every_byte_counted": FRAME_LEN * frames_counted + h.rx_garbage == fed,
            "pty_bytes": link["down_bytes"], "rig_overflow": link["down_overflow"],
            "measure_rate_hz": min(during) if during else None}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hilrig.bench stranger", description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=6.0, help="Nano seconds of flood (default 6)")
    ap.add_argument("--burst", type=int, default=40, help="frames written every 0.15 s (default 40: the line is full)")
    ap.add_argument("--no-record", action="store_true", help="print only; do not write docs/benchmarks/stranger.md")
    args = ap.parse_args(argv)
    if not 0 < args.seconds <= 120:
        ap.error("--seconds: must be above 0 and at most 120")
    if not 1 <= args.burst <= 200:
        ap.error("--burst: must be 1 to 200")

    from groundstation.errors import GroundStationError
    from hilrig.nano import SimNanoError

    try:
        r = flood(args.seconds, args.burst)
    except (GroundStationError, SimNanoError, OSError) as exc:
        print(f"bench stranger: the rig failed: {exc}")
        return 1
    lost = r["fed"] / FRAME_LEN - r["frames_counted"]
    text = "\n".join([
        f"{r['sent']} badly signed frames ({r['pty_bytes']} bytes) written to the pty in {args.seconds:g} s "
        f"({args.burst} every 0.15 s); {r['fed']} bytes reached the Nano's UART (the rig's radio queue "
        f"dropped {r['rig_overflow']}: more than the line carries).", "",
        "| counted in HEALTH | frames / bytes |", "| --- | ---: |",
        f"| rx_bad_signature (mac checked) | {r['bad_signature']} |",
        f"| rx_throttled (refused unchecked) | {r['throttled']} |",
        f"| rx_rejected (broken frames) | {r['rejected']} |",
        f"| rx_garbage (bytes in no delivered frame, lost ones included) | {r['garbage']} B |",
        f"| frames received but not delivered (their bytes are in rx_garbage) | {lost:.0f} "
        f"({lost * FRAME_LEN / r['fed']:.0%}) |", "",
        f"Bytes the UART received: {r['fed']}; {FRAME_LEN} x {r['frames_counted']} + {r['garbage']} = "
        f"{FRAME_LEN * r['frames_counted'] + r['garbage']}: every byte counted: "
        f"{'yes' if r['every_byte_counted'] else 'NO'}. Lowest LIDAR measurement rate in a HEALTH during the "
        f"flood: {r['measure_rate_hz']}/s (310 without a flood)."])
    print(text)
    if not args.no_record:
        path = record("stranger", f"python -m hilrig.bench stranger --seconds {args.seconds:g} --burst {args.burst}",
                      text)
        print(f"written to {path}")
    return 0 if r["every_byte_counted"] else 1
