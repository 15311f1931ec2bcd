"""Benchmark of the Python CRC-16 (CRC-16/CCITT-FALSE): ``binascii.crc_hqx`` against a table-driven loop.

``python -m hilrig.bench crc [--repeat 2000] [--no-record]``

The ground station checks the CRC of every frame from the Nano and computes it for every command;
``groundstation.protocol.crc16`` is ``binascii.crc_hqx(data, 0xFFFF)`` (C). The baseline is the
table-driven pure-Python loop the codec used before, kept here only to be measured against. Both
give the same values on every frame size measured (checked before timing). Timing ratios only: the
absolute figures depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import os
import time

from hilrig.bench import record

SIZES = (9, 16, 64, 255)      # a TRIGGER frame after STX, a DISTANCE frame, larger payloads


def _table():
    table = []
    for i in range(256):
        crc = i << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
        table.append(crc)
    return tuple(table)


_TABLE = _table()


def table_crc16(data: bytes, crc: int = 0xFFFF) -> int:
    """The former pure-Python implementation (the baseline)."""
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ _TABLE[(crc >> 8) ^ byte]
    return crc


def _time(fn, data, repeat, rounds=5):
    """Microseconds a call, the best of ``rounds`` rounds (the least disturbed by other processes)."""
    best = float("inf")
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(repeat):
            fn(data)
        best = min(best, (time.perf_counter() - t0) / repeat * 1e6)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hilrig.bench crc", description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2000, help="calls per size and implementation (default 2000)")
    ap.add_argument("--no-record", action="store_true", help="print only; do not write docs/benchmarks/crc.md")
    args = ap.parse_args(argv)
    if args.repeat < 1:
        ap.error("--repeat: must be at least 1")

    from groundstation.protocol import crc16

    rows = []
    for size in SIZES:
        data = os.urandom(size)
        if crc16(data) != table_crc16(data):
            print(f"crc: binascii and the table differ on {size} bytes")
            return 1
        table_us = _time(table_crc16, data, args.repeat)
        fast_us = _time(crc16, data, args.repeat)
        rows.append((size, table_us, fast_us, table_us / fast_us))
    lines = ["Best of 5 rounds each.", "", "| bytes | table loop (us) | binascii.crc_hqx (us) | ratio |",
             "| ---: | ---: | ---: | ---: |"]
    lines += [f"| {s} | {t:.2f} | {f:.3f} | {r:.1f}x |" for s, t, f, r in rows]
    text = ("Same values on every size (checked before timing). Ratios are what to compare; the lead re-runs the\n"
            "absolute figures on a quiet machine.\n\n" + "\n".join(lines))
    print(text)
    if not args.no_record:
        path = record("crc", f"python -m hilrig.bench crc --repeat {args.repeat}", text)
        print(f"written to {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
