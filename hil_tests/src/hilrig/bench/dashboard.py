"""Does the operator's dashboard slow the flight? Closed-loop flights in the rig with the dashboard
served but no browser on it ("closed") and with a headless chromium showing it the whole flight
("open"), in the same run: the vision's decision time after frame 3 (wall and CPU), the runner's
tick jitter, what the server sent and what the server and the browser cost.

    .venv/bin/python -m hilrig.bench dashboard [--scenario side-1-left-d0] [--speed 1.0] [--pairs 4]
                                               [--stop-after 3] [--screenshots docs] [--with-thread]

The dashboard is served as ``groundstation fly`` serves it: in a process of its own
(``groundstation.view.ViewProcess``). ``--with-thread`` adds a third flight to each group, the page
open with the server on a thread of the flight's process (as it was before): what the own process is
measured against. Beside the tick jitter, the runner's run-queue wait per wake-up tells the
scheduler's part of it from the rest (the interpreter's lock, the tick's own work).

Flights come in pairs, closed and open, the order alternating from pair to pair (closed-open,
open-closed, ...) so that a load that drifts during the run falls on both alike; figures are the
median over the flights of a condition, with their range. Each flight ends ``--stop-after`` mission
seconds after its decision (the operator's LAND: the benchmark measures the approach and the
decision, not the flight to the goal).

The decision's wall time (``after_frame3``: frame 3's features and the decision) is what the
mission waits for, but on a shared machine it mostly measures the machine's load. Beside it the
benchmark measures, over the same span, the CPU time of the vision (its thread and OpenCV's and
BLAS's worker threads: every thread of the process that Python did not start) from
``/proc/self/task/*/schedstat``, and the time the vision's thread waited for a CPU (run queue):
the CPU time shows whether the dashboard makes the vision's own work slower, the wall time minus
the CPU time what it waited for (the GIL, a CPU). Each flight's frames differ (so does the work of
their decision, by tens of per cent), so after each flight the same three frames are analysed again
on this thread, with no flight and no browser (twice, the faster kept): the in-flight figures are
also given as ratios to that reference, which compares the conditions on like work. "Page held"
counts the flights whose server was quiet (the vision first, ``groundstation.view.server``) both
when frame 3 went in and when the decision came out. Tick jitter: the standard deviation of the
runner's tick period (from the flight log's Tick times, in wall milliseconds) and its 99th
percentile. ``--screenshots DIR`` also writes the pictures of docs/operator.md (a live flight just
after its decision, and its replay).
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import resource
import statistics
import sys
import tempfile
import threading
import time

CHROMIUM = "/usr/bin/chromium"
VIEWPORT = {"width": 1720, "height": 1130}   # the whole page: the screenshots of docs/operator.md
CLK_TCK = os.sysconf("SC_CLK_TCK")


def _tick_periods_ms(folder: pathlib.Path, speed: float) -> list[float]:
    times = []
    with open(folder / "flight.jsonl", encoding="utf-8") as f:
        for line in f:
            if '"Tick"' in line:
                rec = json.loads(line)
                if rec.get("event") == "Tick":
                    times.append(float(rec["t"]))
    return [(b - a) / speed * 1000.0 for a, b in zip(times, times[1:])]


def _after_frame3_ms(folder: pathlib.Path) -> list[float]:
    out = []
    with open(folder / "flight.jsonl", encoding="utf-8") as f:
        for line in f:
            if '"decision"' in line:
                rec = json.loads(line)
                if rec.get("kind") == "decision" and "after_frame3" in (rec.get("timings_ms") or {}):
                    out.append(float(rec["timings_ms"]["after_frame3"]))
    return out


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _tasks() -> dict:
    """``{tid: (ns on a CPU, ns waiting for one)}`` of every thread of this process."""
    out = {}
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/schedstat", encoding="ascii") as f:
                run, wait = f.read().split()[:2]
            out[int(tid)] = (int(run), int(wait))
        except (OSError, ValueError):
            pass   # a thread that ended meanwhile
    return out


def _children_cpu_s(prefix: str = "chrom") -> float:
    """CPU seconds used so far by this process's descendants whose name starts with ``prefix``."""
    parent, info = {}, {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", encoding="utf-8", errors="replace") as f:
                stat = f.read()
        except OSError:
            continue
        name = stat[stat.index("(") + 1:stat.rindex(")")]
        fields = stat[stat.rindex(")") + 2:].split()
        parent[int(entry)] = int(fields[1])
        info[int(entry)] = (name, (int(fields[11]) + int(fields[12])) / CLK_TCK)
    me, total = os.getpid(), 0.0
    for pid, (name, cpu) in info.items():
        p, seen = parent.get(pid), 0
        while p not in (None, 0, 1, me) and seen < 64:
            p, seen = parent.get(p), seen + 1
        if p == me and name.startswith(prefix):
            total += cpu
    return total


class VisionMeter:
    """Wraps a runner's analyzer: wall time, CPU time and run-queue wait of each decision, from
    frame 3 in to the decision out (what ``after_frame3`` covers)."""

    def __init__(self, analyzer):
        self.decisions = []        # dicts: wall_ms, cpu_ms (thread_ms of it on the vision's thread), queue_ms
        self._start = None
        self.probe = None          # probe() -> anything, noted at the start and the end (the server's quiet)
        add, decide = analyzer.add, analyzer.decide

        def metered_add(frame, index, lidar_cm=None):
            if index == 3:
                self._start = (_tasks(), time.perf_counter(), self.probe() if self.probe else None)
            return add(frame, index, lidar_cm)

        def metered_decide(*args, **kwargs):
            try:
                return decide(*args, **kwargs)
            finally:
                if self._start is not None:
                    self._finish()

        analyzer.add, analyzer.decide = metered_add, metered_decide

    def _finish(self) -> None:
        wall = time.perf_counter() - self._start[1]
        before, after, probed = self._start[0], _tasks(), self._start[2]
        self._start = None
        me = threading.get_native_id()
        python = {t.native_id for t in threading.enumerate()} - {me}
        cpu = sum(after[tid][0] - before.get(tid, (0, 0))[0] for tid in after if tid not in python)
        queue = after[me][1] - before.get(me, (0, 0))[1] if me in after else 0
        own = after[me][0] - before.get(me, (0, 0))[0] if me in after else 0
        self.decisions.append({"wall_ms": wall * 1e3, "cpu_ms": cpu / 1e6, "thread_ms": own / 1e6,
                               "queue_ms": queue / 1e6,
                               "probe": (probed, self.probe() if self.probe else None)})


def fly_once(scenario: str, folder: pathlib.Path, *, speed: float, browser=None, shots=None,
             stop_after: float | None = None, in_thread: bool = False, drone_process: bool = False) -> dict:
    """One flight with the dashboard served as ``groundstation fly`` serves it (its own process,
    :class:`groundstation.view.ViewProcess`); ``browser``: a Playwright browser to show it in;
    ``stop_after``: mission seconds after the decision when the flight is told to land; ``in_thread``:
    the server on a thread of the flight's process instead (:class:`_ThreadServer`); ``drone_process``: the
    simulated drone in a process of its own (:class:`hilrig.closedloop.ClosedLoop`)."""
    from groundstation.view import ViewProcess

    from ..closedloop import fly

    started = threading.Event()
    box = {}

    def on_runner(runner, rig):
        box["meter"] = VisionMeter(runner.analyzer)
        box["server"] = (_ThreadServer(runner, folder) if in_thread else ViewProcess(runner, folder, port=0)).start()
        box["meter"].probe = lambda: box["server"].quiet    # was the page held?
        box["runner"] = runner
        box["runner_tid"] = threading.get_native_id()      # fly() runs the runner on this thread
        started.set()

    def flight():
        try:
            box["result"] = fly(scenario, folder, speed=speed, max_seconds=150.0, on_runner=on_runner,
                                drone_process=drone_process)
        except BaseException as exc:  # noqa: BLE001 - reported by the main thread
            box["error"] = exc
        finally:
            started.set()

    cpu0, t0, chrome0 = _cpu_s(), time.monotonic(), _children_cpu_s()
    th = threading.Thread(target=flight, name="bench-flight")
    th.start()
    started.wait(120)
    page = None
    drawn = busy = 0
    server_cpu = side_cpu = sched0 = sched1 = None
    try:
        if browser is not None and "server" in box:
            page = browser.new_page(viewport=VIEWPORT)
            page.goto(box["server"].url)
        live_shot = page is not None and shots is not None
        stop_at = None
        while th.is_alive():
            th.join(0.25)
            runner = box.get("runner")
            if runner is None:
                continue
            sched = _task_sched(box["runner_tid"]) if runner.finished is None else None
            if sched is not None:
                sched = (*sched, time.monotonic())
                sched0, sched1 = sched0 or sched, sched
            if stop_after is not None and stop_at is None and box["meter"].decisions:
                stop_at = runner.now() + stop_after
            if stop_at is not None and runner.now() >= stop_at:
                runner.abort("benchmark: measured, landing")
                stop_at = float("inf")
            if live_shot and _past_decision(runner):
                time.sleep(1.5 / speed)    # the decision's picture and arrow on the page
                page.screenshot(path=str(shots / "operator-live.png"))
                live_shot = False
        if live_shot:   # never got past a decision: the page as the flight ended
            page.screenshot(path=str(shots / "operator-live.png"))
        if page is not None:
            drawn = page.evaluate("window.dashboard.frames")
            busy = page.evaluate("window.dashboard.visionBusy")
        th.join()
    finally:
        if page is not None:
            page.close()
        if "server" in box:
            server_cpu = _process_cpu_s(box["server"].pid)
            side_cpu = sum(_task_sched(t.native_id)[0] for t in box["server"]._threads  # noqa: SLF001
                           if t.native_id is not None and _task_sched(t.native_id)) / 1e9
            box["server"].stop()
    if "error" in box:
        raise box["error"]
    result = box["result"]
    periods = _tick_periods_ms(folder, speed)
    reference = reference_decision(folder) if box["meter"].decisions else None
    counters = dict(box["server"].counters)
    return {"ok": bool(box["meter"].decisions), "outcome": result.checks.get("outcome"),
            "wall_s": time.monotonic() - t0, "cpu_s": _cpu_s() - cpu0, "after_frame3_ms": _after_frame3_ms(folder),
            "vision": box["meter"].decisions, "reference": reference, "periods_ms": periods, "frames_drawn": drawn,
            "busy_seen": busy, "server": counters, "server_cpu_s": server_cpu, "side_cpu_s": side_cpu,
            "published": box["server"].published, "video": _video_rates(folder, speed),
            "runner_wait_ms": ((sched1[1] - sched0[1]) / 1e6 / (sched1[2] - sched0[2])
                               if sched0 is not None and sched1[2] > sched0[2] else None),
            # its run-queue wait per tick period (wall), and per tick how late it ran after its sleep
            "runner_wait_per_tick_ms": ((sched1[1] - sched0[1]) / 1e6 / ((sched1[3] - sched0[3]) / box["runner"].period)
                                        if sched0 is not None and sched1[3] > sched0[3] else None),
            "wake_late_ms": [v * 1000.0 for v in getattr(box["runner"], "wake_late_s", ())],
            "browser_cpu_s": _children_cpu_s() - chrome0}


class _ThreadServer:
    """The dashboard served from a thread of the flight's process (``ViewServer`` on ``attach``-ed
    view), with :class:`~groundstation.view.ViewProcess`'s attributes that the benchmark reads."""

    def __init__(self, runner, folder):
        from groundstation.view import FlightView, ViewServer, attach

        self.server = ViewServer(attach(FlightView(folder=folder), runner), port=0)
        self.pid, self.published, self._threads = None, 0, []

    def start(self):
        self.server.start()
        self._threads = [self.server._thread]  # noqa: SLF001 - its CPU: the threads column
        return self

    url = property(lambda self: self.server.url)
    quiet = property(lambda self: self.server._quiet)  # noqa: SLF001
    counters = property(lambda self: self.server.counters)

    def stop(self):
        self.server.stop()


def _video_rates(folder: pathlib.Path, speed: float):
    """``(frames the drone sent, wall seconds)`` over the flight, from its Tick records."""
    first = last = None
    with open(folder / "flight.jsonl", encoding="utf-8") as f:
        for line in f:
            if '"Tick"' in line:
                rec = json.loads(line)
                if rec.get("event") == "Tick" and isinstance(rec.get("video_frames"), int):
                    first = first or (rec["t"], rec["video_frames"])
                    last = (rec["t"], rec["video_frames"])
    if first is None or last[0] <= first[0]:
        return None
    return last[1] - first[1], (last[0] - first[0]) / speed


def _task_sched(tid):
    """``(ns on a CPU, ns waiting for one, times it ran)`` of thread ``tid`` of this process, or None."""
    try:
        with open(f"/proc/self/task/{tid}/schedstat", encoding="ascii") as f:
            return tuple(int(v) for v in f.read().split()[:3])
    except (OSError, ValueError):
        return None


def _process_cpu_s(pid):
    """CPU seconds used so far by process ``pid`` (all its threads), or None."""
    if pid is None:
        return None
    try:
        with open(f"/proc/{pid}/stat", encoding="utf-8", errors="replace") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / CLK_TCK
    except (OSError, ValueError, IndexError):
        return None


def reference_decision(folder: pathlib.Path, repeats: int = 2):
    """The flight's three trigger frames analysed again (no flight, no browser): the fastest of
    ``repeats`` decisions as ``{"wall_ms", "cpu_ms", "queue_ms"}``, or None without three frames."""
    from groundstation.mission.pictures import read_png
    from groundstation.vision import Analyzer

    header, frames = None, {}
    with open(folder / "flight.jsonl", encoding="utf-8") as f:
        for line in f:
            rec = json.loads(line)
            if rec.get("kind") == "header":
                header = rec
            elif rec.get("kind") == "frame" and rec.get("cycle", 1) == 1:
                frames[int(rec["index"])] = rec
    if header is None or set(frames) != {1, 2, 3}:
        return None
    images = {i: read_png(folder / frames[i]["file"]) for i in (1, 2, 3)}
    best = None
    for _ in range(repeats):
        analyzer = Analyzer(**(header.get("vision") or {}))
        meter = VisionMeter(analyzer)
        for i in (1, 2, 3):
            analyzer.add(images[i], i, lidar_cm=frames[i].get("measured_cm"))
        analyzer.decide()
        d = meter.decisions[0]
        if best is None or d["cpu_ms"] < best["cpu_ms"]:
            best = d
    return best


def _past_decision(runner) -> bool:
    state = getattr(getattr(runner, "mission", None), "state", None)
    return getattr(state, "value", str(state)) in ("SIDESTEP", "PASS")


def replay_shot(folder: pathlib.Path, browser, path: pathlib.Path) -> None:
    """A screenshot of the replay of ``folder``, stopped just after its decision."""
    from groundstation.view import FlightView, ReplayPlayer, ViewServer

    view = FlightView(folder=folder, mode="replay")
    player = ReplayPlayer(folder, view)
    with ViewServer(view, port=0, player=player) as server:
        page = browser.new_page(viewport=VIEWPORT)
        page.goto(server.url)
        page.wait_for_function("window.dashboard.state !== null")
        for _ in range(60):   # a flight on a loaded machine may hold for its video many times first
            page.click("#rp-next")
            page.wait_for_timeout(150)
            if page.text_content("#state-name") in ("SIDESTEP", "PASS"):
                break
        page.wait_for_timeout(800)
        page.screenshot(path=str(path))
        page.close()


def _stats(values):
    if not values:
        return None, None, None
    s = sorted(values)
    p99 = s[min(len(s) - 1, int(round(0.99 * (len(s) - 1))))]
    return statistics.fmean(s), statistics.pstdev(s), p99


def _median(values):
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else None


def _spread(values, fmt):
    values = [v for v in values if v is not None]
    if not values:
        return "-"
    med = format(statistics.median(values), fmt)
    return med if len(values) == 1 else f"{med} ({format(min(values), fmt)}-{format(max(values), fmt)})"


def add_flight_arguments(p: argparse.ArgumentParser, *, pairs: int, pairs_help: str) -> None:
    """--scenario, --speed and --pairs: the flights of this benchmark and of ``ticks``."""
    p.add_argument("--scenario", default="side-1-left-d0")
    p.add_argument("--speed", type=float, default=1.0, help="simulated seconds per wall second (default %(default)s)")
    p.add_argument("--pairs", type=int, default=pairs, help=f"{pairs_help} (default %(default)s)")


def flight_arguments_problem(args) -> str | None:
    """What is wrong with --pairs or --speed, in one line (None: nothing)."""
    if args.pairs < 1:
        return "--pairs must be at least 1"
    if not 0.05 <= args.speed <= 4.0:
        return "--speed must be within 0.05-4"
    return None


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m hilrig.bench dashboard", description=__doc__.split("\n\n")[0])
    add_flight_arguments(p, pairs=4, pairs_help="closed/open flight pairs")
    p.add_argument("--stop-after", type=float, default=3.0, metavar="S",
                   help="land S mission seconds after the decision; 0: fly to the goal (default %(default)s)")
    p.add_argument("--screenshots", metavar="DIR", help="also write docs/operator.md's pictures into DIR")
    p.add_argument("--with-thread", action="store_true",
                   help="a third flight in each group: the page open with the server on a thread of the flight's "
                        "process (how it was served before; what the own process is measured against)")
    p.add_argument("--drone-process", action="store_true",
                   help="the simulated drone in a process of its own, as a real drone is (default: threads of the "
                        "flight's process, as in every rig flight)")
    args = p.parse_args(argv)
    prog = "python -m hilrig.bench dashboard: error:"
    problem = flight_arguments_problem(args)
    if problem:
        print(f"{prog} {problem}", file=sys.stderr)
        return 2
    if not 0.0 <= args.stop_after <= 100.0:
        print(f"{prog} --stop-after must be within 0-100 s", file=sys.stderr)
        return 2
    if not os.path.exists("/proc/self/task"):
        print(f"{prog} needs Linux's /proc (per-thread CPU times)", file=sys.stderr)
        return 2
    if not os.path.exists(CHROMIUM):
        print(f"{prog} {CHROMIUM} is missing (tools/ensure-apt.sh installs it)", file=sys.stderr)
        return 2
    from playwright.sync_api import sync_playwright

    from .. import bench

    shots = None if args.screenshots is None else pathlib.Path(args.screenshots)
    if shots is not None:
        shots.mkdir(parents=True, exist_ok=True)
    stop_after = args.stop_after or None
    conditions = ["closed", "open"] + (["thread"] if args.with_thread else [])
    runs = {cond: [] for cond in conditions}
    t_start = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="bench-dashboard-") as tmp, sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM)
        try:
            for i in range(args.pairs):
                # the order changes from group to group (closed-open, open-closed, ...; with the thread:
                # rotated), so that a load drifting during the run falls on every condition alike
                order = conditions[i % len(conditions):] + conditions[:i % len(conditions)]
                for cond in (order if args.with_thread else (conditions if i % 2 == 0 else conditions[::-1])):
                    folder = pathlib.Path(tmp) / f"{cond}{i}"
                    want_shot = shots if (cond == "open" and not runs["open"]) else None
                    r = fly_once(args.scenario, folder, speed=args.speed, browser=None if cond == "closed" else browser,
                                 shots=want_shot, stop_after=stop_after, in_thread=cond == "thread",
                                 drone_process=args.drone_process)
                    runs[cond].append(r)
                    # a flight that never got going (the rig late on a loaded machine) has no ticks
                    mean, sd, p99 = (float("nan") if v is None else v for v in _stats(r["periods_ms"]))
                    v = r["vision"][0] if r["vision"] else {}
                    ref = r["reference"] or {}
                    print(f"{cond:6s} flight {len(runs[cond])}: {r['outcome']}; decision after frame 3 "
                          f"{v.get('wall_ms', float('nan')):.0f} ms wall, {v.get('cpu_ms', float('nan')):.0f} ms CPU, "
                          f"{v.get('queue_ms', float('nan')):.0f} ms waiting for a CPU (the same frames again: "
                          f"{ref.get('wall_ms', float('nan')):.0f} ms wall, {ref.get('cpu_ms', float('nan')):.0f} ms "
                          f"CPU); {v.get('thread_ms', float('nan')):.0f} ms CPU on the vision's own thread; page "
                          f"held at frame 3 / at the decision: {v.get('probe')}; tick period {mean:.2f} ms, "
                          f"sd {sd:.2f} ms, p99 {p99:.2f} ms; frames sent {r['server'].get('frames_sent', 0)}, drawn "
                          f"{r['frames_drawn']}; server {r['server_cpu_s'] or 0:.1f} s CPU, browser "
                          f"{r['browser_cpu_s']:.1f} s CPU; process {r['cpu_s']:.1f} s CPU in {r['wall_s']:.0f} s",
                          flush=True)
                    if want_shot is not None:
                        replay_shot(folder, browser, shots / "operator-replay.png")
        finally:
            browser.close()
    elapsed = time.monotonic() - t_start

    def agg(cond):
        return agg_of(runs[cond])

    def agg_of(rs):
        first = [r["vision"][0] if r["vision"] else {} for r in rs]
        refs = [r["reference"] or {} for r in rs]

        def ratio(key):
            return [v[key] / ref[key] if v.get(key) and ref.get(key) else None for v, ref in zip(first, refs)]
        sds = [_stats(r["periods_ms"])[1] for r in rs]
        p99s = [_stats(r["periods_ms"])[2] for r in rs]
        return {"n": len(rs), "decided": sum(1 for r in rs if r["ok"]),
                "wall": [v.get("wall_ms") for v in first], "cpu": [v.get("cpu_ms") for v in first],
                "queue": [v.get("queue_ms") for v in first], "sd": sds, "p99": p99s,
                "wall_ratio": ratio("wall_ms"), "cpu_ratio": ratio("cpu_ms"),
                "held": sum(1 for v in first if v.get("probe") == (True, True)),
                "period": [_stats(r["periods_ms"])[0] for r in rs],
                "sent": sum(r["server"].get("frames_sent", 0) for r in rs), "drawn": sum(r["frames_drawn"] for r in rs),
                "states": sum(r["server"].get("states_sent", 0) for r in rs),
                "quiet_s": sum(r["server"].get("quiet_s", 0.0) for r in rs),
                "backoffs": sum(r["server"].get("video_backoffs", 0) for r in rs),
                "server_cpu": [r["server_cpu_s"] / r["wall_s"] * 100 if r["server_cpu_s"] is not None else None for r in rs],
                "side_cpu": [r["side_cpu_s"] / r["wall_s"] * 100 if r["side_cpu_s"] is not None else None for r in rs],
                "runner_wait": [r["runner_wait_ms"] for r in rs],
                "rq_tick": [r["runner_wait_per_tick_ms"] for r in rs],
                "wake_mean": [_stats(r["wake_late_ms"])[0] for r in rs],
                "wake_p99": [_stats(r["wake_late_ms"])[2] for r in rs],
                "wake_over2": [100.0 * sum(1 for v in r["wake_late_ms"] if v > 2.0) / len(r["wake_late_ms"])
                               if r["wake_late_ms"] else None for r in rs],
                "drone_fps": [r["video"][0] / r["video"][1] if r["video"] else None for r in rs],
                "sent_fps": [r["server"].get("frames_sent", 0) / r["video"][1] if r["video"] else None for r in rs],
                "browser_cpu": [r["browser_cpu_s"] / r["wall_s"] * 100 for r in rs],
                "encode_ms": (1000.0 * sum(r["server"].get("encode_s", 0) for r in rs) /
                              max(1, sum(r["server"].get("frames_encoded", 0) for r in rs)))}

    c, o = agg("closed"), agg("open")
    th = agg("thread") if args.with_thread else None

    def diff(key, other=None):
        a, b = _median(c[key]), _median((other or o)[key])
        return None if a in (None, 0) or b is None else 100.0 * (b - a) / a

    def f(v, fmt=".1f"):
        return "-" if v is None else format(v, fmt)

    lines = [
        "| dashboard | flights (decided) | decision after frame 3, wall (ms) | its CPU time (ms) | waiting for a CPU (ms) "
        "| tick period (ms) | tick jitter sd (ms) | tick p99 (ms) | runner's wait for a CPU per wake-up (ms) "
        "| frames sent / drawn | video: the drone's / sent (frames/s) | states sent "
        "| server process CPU (% of a core) | its threads in the flight's process (% of a core) "
        "| browser CPU (% of a core) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    ratio_lines = [
        "| dashboard | decision wall / the same frames again | decision CPU / the same frames again "
        "| page held from frame 3 to the decision (flights) |",
        "| --- | --- | --- | --- |",
    ]
    rows = [("closed (served, no browser)", c), ("open (headless chromium)", o)]
    if th is not None:
        rows.append(("open, server on a thread of the flight's process", th))
    for name, a in rows:
        lines.append(f"| {name} | {a['n']} ({a['decided']}) | {_spread(a['wall'], '.0f')} | {_spread(a['cpu'], '.0f')} "
                     f"| {_spread(a['queue'], '.0f')} | {_spread(a['period'], '.2f')} | {_spread(a['sd'], '.2f')} "
                     f"| {_spread(a['p99'], '.1f')} | {_spread(a['runner_wait'], '.2f')} | {a['sent']} / {a['drawn']} "
                     f"| {_spread(a['drone_fps'], '.1f')} / {_spread(a['sent_fps'], '.1f')} | {a['states']} "
                     f"| {_spread(a['server_cpu'], '.1f')} | {_spread(a['side_cpu'], '.2f')} "
                     f"| {_spread(a['browser_cpu'], '.1f')} |")
        ratio_lines.append(f"| {name} | {_spread(a['wall_ratio'], '.2f')} | {_spread(a['cpu_ratio'], '.2f')} "
                           f"| {a['held']} of {a['n']} |")
    d_wall, d_cpu, d_sd, d_p99 = diff("wall"), diff("cpu"), diff("sd"), diff("p99")
    period = _median(c["period"]) or 40.0

    def per_period(key, a=c, b=o):
        x, y = _median(a[key]), _median(b[key])
        return None if x is None or y is None else 100.0 * (y - x) / period

    # A/A: what the measurement itself makes of no difference: the closed flights of the even pairs
    # against those of the odd pairs (as many run first as second)
    aa = None
    if len(runs["closed"]) >= 2:
        halves = [agg_of(runs["closed"][0::2]), agg_of(runs["closed"][1::2])]
        aa = {key: (None if not _median(halves[0][key]) or _median(halves[1][key]) is None else
                    100.0 * (_median(halves[1][key]) - _median(halves[0][key])) / _median(halves[0][key]))
              for key in ("wall", "cpu", "sd", "p99", "wake_mean")}
        aa["sd_period"] = per_period("sd", *halves)
        aa["p99_period"] = per_period("p99", *halves)
    d_rwall, d_rcpu = diff("wall_ratio"), diff("cpu_ratio")
    under = {k: v is not None and v < 5.0 for k, v in (("wall", d_wall), ("cpu", d_cpu), ("sd", d_sd),
                                                           ("rcpu", d_rcpu), ("p99", d_p99),
                                                           ("sd_period", per_period("sd")),
                                                           ("p99_period", per_period("p99")))}
    late_lines = [
        "| dashboard | after its sleep the loop ran late by, mean (ms) | p99 (ms) | ticks late by over 2 ms (%) "
        "| the runner's wait for a CPU per tick (run queue, ms) |",
        "| --- | --- | --- | --- | --- |",
    ]
    for name, a in rows:
        late_lines.append(f"| {name} | {_spread(a['wake_mean'], '.2f')} | {_spread(a['wake_p99'], '.1f')} "
                          f"| {_spread(a['wake_over2'], '.1f')} | {_spread(a['rq_tick'], '.2f')} |")
    lines += ["", *ratio_lines, "", *late_lines]
    lines += [
        "",
        f"Open vs closed (medians): decision after frame 3 {f(d_wall, '+.1f')} % wall, {f(d_cpu, '+.1f')} % CPU time; "
        f"against the same frames analysed again {f(d_rwall, '+.1f')} % wall, {f(d_rcpu, '+.1f')} % CPU; "
        f"tick jitter (sd) {f(d_sd, '+.1f')} %, tick p99 {f(d_p99, '+.1f')} %, the runner's wait for a CPU {f(diff('runner_wait'), '+.1f')} %. Under the issue's 5 %: decision wall "
        f"{'yes' if under['wall'] else 'NO'}, decision CPU {'yes' if under['cpu'] else 'NO'}, decision CPU on like "
        f"work (ratio) {'yes' if under['rcpu'] else 'NO'}, tick jitter (sd) {'yes' if under['sd'] else 'NO'}, tick p99 "
        f"{'yes' if under['p99'] else 'NO'}.",
        f"Relative to the tick period ({period:.2f} ms), open vs closed: tick jitter (sd) "
        f"{f(per_period('sd'), '+.2f')} %, tick p99 {f(per_period('p99'), '+.2f')} %; the loop's lateness after its "
        f"sleep (mean) {f(per_period('wake_mean'), '+.2f')} %. Under 5 % of the period: tick jitter (sd) "
        f"{'yes' if under['sd_period'] else 'NO'}, tick p99 {'yes' if under['p99_period'] else 'NO'}.",
        ("A/A (the closed flights of the even pairs against those of the odd pairs: what the measurement makes of no "
         "difference): " + ("only one closed flight" if aa is None else
                            f"decision after frame 3 {f(aa['wall'], '+.1f')} % wall, {f(aa['cpu'], '+.1f')} % CPU; tick "
                            f"jitter (sd) {f(aa['sd'], '+.1f')} % ({f(aa['sd_period'], '+.2f')} % of the period), tick "
                            f"p99 {f(aa['p99'], '+.1f')} % ({f(aa['p99_period'], '+.2f')} % of the period), the loop's "
                            f"lateness after its sleep {f(aa['wake_mean'], '+.1f')} %.")),
        *([] if th is None else [
            f"Open with the server on a thread of the flight's process vs closed (medians): decision after frame 3 "
            f"{f(diff('wall', th), '+.1f')} % wall, {f(diff('cpu', th), '+.1f')} % CPU; tick jitter (sd) "
            f"{f(diff('sd', th), '+.1f')} %, tick p99 {f(diff('p99', th), '+.1f')} %, the runner's wait for a CPU "
            f"{f(diff('runner_wait', th), '+.1f')} %."]),
        f"Video: {o['sent']} frames sent, each as soon as the browser had drawn the one before (up to the drone's "
        f"rate, fewer while the flight's ticks came late: {o['backoffs']} backoffs), 320 px wide, "
        f"{f(o['encode_ms'], '.2f')} ms to scale and encode one (in the server's process); the server held video "
        f"and state for {o['quiet_s']:.1f} s in all (open flights) while the vision worked.",
        "",
        "Why ticks came late with the page open, measured tick by tick before and after the runner's fix "
        "(docs/benchmarks/dashboard-ticks.md, `python -m hilrig.bench ticks`): the runner's thread waited for a "
        "core at its wake-up, and for the interpreter's lock at the wake-up and at each of its tick's log writes "
        "(Python's 5 ms switch interval each time), longer when the lock's holder (in the rig mostly the simulated "
        "drone's LIDAR ray casting, by py-spy --gil) was preempted by the browser. The runner now runs its loop "
        "under SCHED_FIFO where the system permits it (the rig runs as root), with a 1 ms switch interval and one write of "
        "the log per tick (groundstation.sched, docs/operator.md). The A/A line says how far apart two groups of "
        "closed flights come out: a difference of that size between open and closed is not the page's. The "
        "standard deviation of the period moves with a single late tick (one in 500 late by 170 ms makes about 8 ms "
        "of it on its own): the p99 is the steadier figure.",
        "",
        f"Scenario {args.scenario}, speed x{args.speed:g}, {args.pairs} pair(s) of flights (closed/open, the order "
        f"alternating), each landed {f(stop_after, 'g')} mission s after its decision; {elapsed:.0f} s in all. "
        "Figures: median over the flights (range). Decision: one per flight, the span of the vision's `after_frame3` "
        "(frame 3's features and the decision); CPU time of the vision's thread and of the process's non-Python "
        "threads (OpenCV's, BLAS's) over that span, and the run-queue wait of the vision's thread "
        "(/proc/self/task/*/schedstat). Ticks: the runner's Tick times from the flight log, in wall ms; the runner's "
        "wait for a CPU: its thread's run-queue time per time it ran (schedstat). The dashboard is served as "
        "`groundstation fly` serves it: its own process (groundstation.view.ViewProcess, nice 10), fed from the flight "
        "folder and with frames copied into shared memory on its request by a thread of the flight's process (its "
        "CPU: the threads column). "
        + ("The simulated drone runs in a process of its own (`--drone-process`: hilrig.ardrone.process, as a real "
           "drone shares nothing with the ground station; the runner reads its true pose from shared memory), "
           if args.drone_process else
           "The simulated drone runs in the flight's process (as in every rig flight; `--drone-process` puts it in "
           "its own), ")
        + "in both conditions alike.",
        "Wall-time figures need a quiet machine: the lead re-runs this command before quoting them.",
    ]
    text = "\n".join(lines)
    print(text)
    bench.record("dashboard", "python -m hilrig.bench dashboard " + " ".join(argv if argv is not None else sys.argv[1:]),
                 text)
    return 0 if c["decided"] == c["n"] and o["decided"] == o["n"] else 1


if __name__ == "__main__":
    sys.exit(main())
