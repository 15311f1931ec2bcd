"""Entry point of ``python -m hilrig.bench``."""

from __future__ import annotations

import importlib
import sys

BENCHMARKS = {
    "nano": "hilrig.bench.nano",      # trigger latency, measurement rate, simulator speed
    "vision": "hilrig.bench.vision",  # quality over the scenario catalogue, Table 3, speed
    "video": "hilrig.bench.video",    # video ingest against plain decoding, render-to-frame latency
    "simdrone": "hilrig.bench.simdrone",  # simulated drone: render, encode, real-time frame rate
    "mission": "hilrig.bench.mission",  # closed-loop flights: outcome, frame matching against newest-frame
    "campaign": "hilrig.bench.campaign",  # the paper's experiment: every case, N randomised trials, paths drawn
}


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in (*BENCHMARKS, "all"):
        print(f"usage: python -m hilrig.bench {{{'|'.join(BENCHMARKS)}|all}} [options]", file=sys.stderr)
        return 2
    names = list(BENCHMARKS) if argv[0] == "all" else [argv[0]]
    status = 0
    for name in names:
        module = importlib.import_module(BENCHMARKS[name])
        status |= int(module.main(argv[1:] if argv[0] != "all" else []) or 0)
    return status


if __name__ == "__main__":
    sys.exit(main())
