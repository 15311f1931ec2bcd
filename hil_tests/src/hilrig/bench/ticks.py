"""Where a late tick of the runner goes, with the dashboard closed and open, before and after the fix
of docs/benchmarks/dashboard.md (the interpreter's lock handed over within 1 ms, one write of the
flight log per tick, the control loop real-time where permitted): the diagnosis behind that benchmark.

    .venv/bin/python -m hilrig.bench ticks [--pairs 2] [--scenario side-1-left-d0] [--speed 1.0]

Each group flies the four conditions (closed/open x before/after), the order reversed from group to
group. "Before" runs the same code with the switch interval left at Python's 5 ms, the flight log
flushed line by line and no real-time policy (the short time slice only), as the runner did. Per tick that slept, the runner's thread is measured around
its sleep: how late the loop ran again after the sleep's end, how much of that it spent in the run
queue (waiting for a core: ``/proc/thread-self/schedstat``) and whether it woke more than once (it
went to sleep again on the way: waiting for the interpreter's lock); and the time of the tick's own
work (``Runner._tick``: the Nano's messages, navdata, the mission's step, the log). The hooks read
two small files per tick on the runner's thread: the figures compare the conditions, they are not
the runner's figures without them. After the fix a thread waiting for the lock wakes every
millisecond (the switch interval) instead of every 5: "woke again" then counts shorter waits.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import pathlib
import statistics
import sys
import tempfile
import time
import types

CONDITIONS = ("closed, before", "open, before", "closed, after", "open, after")


def _schedstat():
    with open("/proc/thread-self/schedstat", encoding="ascii") as f:
        run, wait, count = f.read().split()[:3]
    return int(wait), int(count)


class TickProbe:
    """Hooks on the runner's sleep and tick (installed for one flight by :meth:`installed`)."""

    def __init__(self):
        self.sleeps = []   # (ms late after the sleep, ms of it in the run queue, wake-ups)
        self.work_ms = []  # each Runner._tick

    def _sleep(self, seconds):
        t0, (q0, n0) = time.monotonic(), _schedstat()
        time.sleep(seconds)
        t1, (q1, n1) = time.monotonic(), _schedstat()
        self.sleeps.append(((t1 - t0 - seconds) * 1e3, (q1 - q0) / 1e6, n1 - n0))

    @contextlib.contextmanager
    def installed(self, fixed: bool):
        import groundstation.mission.runner as runner_module
        from groundstation.mission.flightlog import FlightLog

        saved = (runner_module.time, runner_module.Runner._tick, runner_module.shorten_switch_interval,
                 FlightLog.batch, runner_module.ask_realtime)
        tick, probe = saved[1], self

        def timed_tick(runner):
            t0 = time.perf_counter()
            try:
                tick(runner)
            finally:
                probe.work_ms.append((time.perf_counter() - t0) * 1e3)

        runner_module.time = types.SimpleNamespace(monotonic=time.monotonic, perf_counter=time.perf_counter,
                                                   time=time.time, sleep=self._sleep)
        runner_module.Runner._tick = timed_tick
        if not fixed:
            runner_module.shorten_switch_interval = sys.getswitchinterval   # left as it is: Python's 5 ms
            FlightLog.batch = lambda log: contextlib.nullcontext(log)       # flushed line by line
            runner_module.ask_realtime = lambda: False                      # the short slice only
        try:
            yield self
        finally:
            (runner_module.time, runner_module.Runner._tick, runner_module.shorten_switch_interval,
             FlightLog.batch, runner_module.ask_realtime) = saved


def _p(values, q):
    s = sorted(values)
    return s[min(len(s) - 1, int(round(q * (len(s) - 1))))] if s else float("nan")


def flight_figures(probe: TickProbe, periods) -> dict:
    late = [s[0] for s in probe.sleeps]
    return {"sd": statistics.pstdev(periods) if len(periods) > 1 else float("nan"), "p99": _p(periods, 0.99),
            "late_mean": statistics.fmean(late) if late else float("nan"),
            "queue_mean": statistics.fmean(s[1] for s in probe.sleeps) if late else float("nan"),
            "late_2": 100.0 * sum(v > 2.0 for v in late) / max(1, len(late)),
            "late_2_not_queue": 100.0 * sum(s[0] - s[1] > 2.0 for s in probe.sleeps) / max(1, len(late)),
            "woke_again": 100.0 * sum(s[2] > 1 for s in probe.sleeps) / max(1, len(late)),
            "work_mean": statistics.fmean(probe.work_ms) if probe.work_ms else float("nan"),
            "work_2": 100.0 * sum(v > 2.0 for v in probe.work_ms) / max(1, len(probe.work_ms)),
            "work_p99": _p(probe.work_ms, 0.99)}


COLUMNS = [("sd", "tick jitter sd (ms)", ".2f"), ("p99", "tick p99 (ms)", ".1f"),
           ("late_mean", "late after the sleep, mean (ms)", ".2f"),
           ("queue_mean", "of it in the run queue (ms)", ".2f"),
           ("late_2", "ticks late > 2 ms (%)", ".1f"),
           ("late_2_not_queue", "late > 2 ms not in the run queue (%)", ".1f"),
           ("woke_again", "woke again before running (%)", ".0f"),
           ("work_mean", "tick's work, mean (ms)", ".2f"), ("work_2", "tick's work > 2 ms (%)", ".1f"),
           ("work_p99", "tick's work p99 (ms)", ".1f")]


def main(argv=None) -> int:
    from .dashboard import add_flight_arguments, flight_arguments_problem

    p = argparse.ArgumentParser(prog="python -m hilrig.bench ticks", description=__doc__.split("\n\n")[0])
    add_flight_arguments(p, pairs=2, pairs_help="groups of the four flights")
    args = p.parse_args(argv)
    prog = "python -m hilrig.bench ticks: error:"
    problem = flight_arguments_problem(args)
    if problem:
        print(f"{prog} {problem}", file=sys.stderr)
        return 2
    if not pathlib.Path("/proc/thread-self/schedstat").exists():
        print(f"{prog} needs Linux's /proc/thread-self/schedstat", file=sys.stderr)
        return 2
    from .dashboard import CHROMIUM, fly_once

    if not pathlib.Path(CHROMIUM).exists():
        print(f"{prog} {CHROMIUM} is missing (tools/ensure-apt.sh installs it)", file=sys.stderr)
        return 2
    from playwright.sync_api import sync_playwright

    from .. import bench

    figures = {c: [] for c in CONDITIONS}
    started = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="bench-ticks-") as tmp, sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM)
        try:
            for i in range(args.pairs):
                for cond in (CONDITIONS if i % 2 == 0 else CONDITIONS[::-1]):
                    probe = TickProbe()
                    with probe.installed(fixed=cond.endswith("after")):
                        r = fly_once(args.scenario, pathlib.Path(tmp) / f"{i}-{cond.replace(', ', '-')}",
                                     speed=args.speed, browser=browser if cond.startswith("open") else None,
                                     stop_after=3.0)
                    fig = flight_figures(probe, r["periods_ms"])
                    figures[cond].append(fig)
                    print(f"{cond:14s} flight {len(figures[cond])}: " + json.dumps({k: round(v, 2) for k, v in fig.items()}),
                          flush=True)
        finally:
            browser.close()

    def cell(cond, key, fmt):
        vals = [f[key] for f in figures[cond] if f[key] == f[key]]
        if not vals:
            return "-"
        med = format(statistics.median(vals), fmt)
        return med if len(vals) == 1 else f"{med} ({format(min(vals), fmt)}-{format(max(vals), fmt)})"

    lines = ["| condition | " + " | ".join(title for _, title, _ in COLUMNS) + " |",
             "| --- " * (len(COLUMNS) + 1) + "|"]
    for cond in CONDITIONS:
        lines.append(f"| {cond} | " + " | ".join(cell(cond, k, fmt) for k, _, fmt in COLUMNS) + " |")
    lines += ["", f"Scenario {args.scenario}, speed x{args.speed:g}, {args.pairs} group(s) of the four flights (the "
              f"order reversed from group to group), each landed 3 mission s after its decision; "
              f"{time.monotonic() - started:.0f} s in all. Figures: median over the flights (range). " + __doc__.split("\n\n")[2]
              .replace("\n", " ")]
    text = "\n".join(lines)
    print(text)
    bench.record("dashboard-ticks", "python -m hilrig.bench ticks " + " ".join(argv if argv is not None else sys.argv[1:]),
                 text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
