"""Entry point of ``python -m hilrig.bench``: ``python -m hilrig.bench NAME [options]`` or ``all``.

``--help`` lists the benchmarks; ``python -m hilrig.bench NAME --help`` gives that benchmark's options.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# Tools that need a file argument, left out of "all".
NOT_IN_ALL = ("vision-same",)
# name: (module, what it measures). The modules are imported only when run: --help stays instant.
BENCHMARKS = {
    "nano": ("hilrig.bench.nano", "trigger latency, measurement rate, simulator speed"),
    "vision": ("hilrig.bench.vision", "decision quality over the scenario catalogue, Table 3, speed"),
    "vision-same": ("hilrig.bench.vision_same", "the vision's decisions fingerprinted, compared with a recorded run "
                                                "(--record FILE or --against FILE; not part of all)"),
    "video": ("hilrig.bench.video", "video ingest against plain decoding, render-to-frame latency"),
    "simdrone": ("hilrig.bench.simdrone", "simulated drone: render, encode, real-time frame rate"),
    "mission": ("hilrig.bench.mission", "closed-loop flights: outcome, frame matching against newest-frame"),
    "crc": ("hilrig.bench.crc", "the Python CRC-16: binascii.crc_hqx against a table-driven loop"),
    "dashboard": ("hilrig.bench.dashboard", "the operator's dashboard open vs closed: vision and tick timing"),
    "ticks": ("hilrig.bench.ticks", "where a late runner tick goes, dashboard open/closed, before/after its fix"),
    "campaign": ("hilrig.bench.campaign", "the paper's experiment: every case, N randomised trials, paths drawn"),
    "stranger": ("hilrig.bench.stranger", "a stranger's flood on the firmware: every frame and byte counted"),
}


def build_parser() -> argparse.ArgumentParser:
    from groundstation.logsetup import add_verbosity_options

    listing = "\n".join(f"  {name:<9} {what}" for name, (_, what) in BENCHMARKS.items())
    p = argparse.ArgumentParser(
        prog="python -m hilrig.bench", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Benchmarks: each prints its figures and writes them to docs/benchmarks/NAME.md with "
                    "the command that produced them.",
        epilog=f"benchmarks:\n{listing}\n  all       every one with its defaults\n\n"
               "python -m hilrig.bench NAME --help lists the options of NAME.")
    p.add_argument("benchmark", choices=(*BENCHMARKS, "all"), metavar="NAME",
                   help="one of " + ", ".join(BENCHMARKS) + ", or all")
    p.add_argument("options", nargs=argparse.REMAINDER, help="options of the benchmark (see NAME --help)")
    add_verbosity_options(p)
    return p


def _split_verbosity(options):
    """-v/-q given after NAME belong to this dispatcher, not to the benchmark's own parser."""
    from groundstation.logsetup import add_verbosity_options

    p = argparse.ArgumentParser(add_help=False)
    add_verbosity_options(p)
    known, rest = p.parse_known_args(options)
    return known.verbose, known.quiet, rest


def main(argv=None) -> int:
    from groundstation.logsetup import configure

    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    if not [a for a in argv if not a.startswith("-")] and not {"-h", "--help"} & set(argv):
        parser.error("give a benchmark NAME (" + ", ".join(BENCHMARKS) + " or all); --help lists them")
    args = parser.parse_args(argv)
    verbose, quiet, rest = _split_verbosity(args.options)
    configure(args.verbose + verbose, args.quiet + quiet)
    if args.benchmark == "all" and rest:
        print("python -m hilrig.bench: error: 'all' runs every benchmark with its defaults: no options",
              file=sys.stderr)
        return 2
    names = [n for n in BENCHMARKS if n not in NOT_IN_ALL] if args.benchmark == "all" else [args.benchmark]
    status = 0
    for name in names:
        module = importlib.import_module(BENCHMARKS[name][0])
        status |= int(module.main(rest) or 0)
    return status


if __name__ == "__main__":
    sys.exit(main())
