"""Does the operator's dashboard slow the flight? Closed-loop flights in the rig with the dashboard
served but no browser on it ("closed") and with a headless chromium showing it the whole flight
("open"), in the same run: the vision's decision time after frame 3, the runner's tick jitter,
what the server sent and what it cost.

    .venv/bin/python -m hilrig.bench dashboard [--scenario side-1-left-d0] [--speed 0.5] [--pairs 1]
                                               [--screenshots docs]

Flights alternate closed, open, closed, open, ... (``--pairs``) so that a load that changes during
the run falls on both. Tick jitter: the standard deviation of the runner's tick period (from the
flight log's Tick times, in wall milliseconds) and its 99th percentile. ``--screenshots DIR`` also
writes the pictures of docs/operator.md (a live flight just after its decision, and its replay).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import resource
import statistics
import sys
import tempfile
import threading
import time

CHROMIUM = "/usr/bin/chromium"
VIEWPORT = {"width": 1720, "height": 1130}   # the whole page: the screenshots of docs/operator.md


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


def fly_once(scenario: str, folder: pathlib.Path, *, speed: float, browser=None, shots=None) -> dict:
    """One flight with the dashboard served; ``browser``: a Playwright browser to show it in."""
    from groundstation.view import FlightView, ViewServer, attach

    from ..closedloop import fly

    started = threading.Event()
    box = {}

    def on_runner(runner, rig):
        view = attach(FlightView(folder=folder), runner)
        box["server"] = ViewServer(view, port=0).start()
        box["runner"] = runner
        started.set()

    def flight():
        try:
            box["result"] = fly(scenario, folder, speed=speed, max_seconds=150.0, on_runner=on_runner)
        except BaseException as exc:  # noqa: BLE001 - reported by the main thread
            box["error"] = exc
        finally:
            started.set()

    cpu0, t0 = _cpu_s(), time.monotonic()
    th = threading.Thread(target=flight, name="bench-flight")
    th.start()
    started.wait(120)
    page = None
    drawn = 0
    try:
        if browser is not None and "server" in box:
            page = browser.new_page(viewport=VIEWPORT)
            page.goto(box["server"].url)
            live_shot = shots is not None
            while th.is_alive():
                th.join(0.25)
                if live_shot and _past_decision(box["runner"]):
                    time.sleep(1.5 / speed)    # the decision's picture and arrow on the page
                    page.screenshot(path=str(shots / "operator-live.png"))
                    live_shot = False
            if live_shot:   # never got past a decision: the page as the flight ended
                page.screenshot(path=str(shots / "operator-live.png"))
            drawn = page.evaluate("window.dashboard.frames")
        th.join()
    finally:
        if page is not None:
            page.close()
        if "server" in box:
            box["server"].stop()
    if "error" in box:
        raise box["error"]
    result = box["result"]
    periods = _tick_periods_ms(folder, speed)
    counters = dict(box["server"].counters)
    return {"ok": result.ok, "outcome": result.checks.get("outcome"), "wall_s": time.monotonic() - t0,
            "cpu_s": _cpu_s() - cpu0, "after_frame3_ms": _after_frame3_ms(folder), "periods_ms": periods,
            "frames_drawn": drawn, "server": counters}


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


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m hilrig.bench dashboard", description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="side-1-left-d0")
    p.add_argument("--speed", type=float, default=0.5)
    p.add_argument("--pairs", type=int, default=1, help="closed/open flight pairs (default %(default)s)")
    p.add_argument("--screenshots", metavar="DIR", help="also write docs/operator.md's pictures into DIR")
    args = p.parse_args(argv)
    if args.pairs < 1:
        print("python -m hilrig.bench dashboard: error: --pairs must be at least 1", file=sys.stderr)
        return 2
    from playwright.sync_api import sync_playwright

    from .. import bench

    shots = None if args.screenshots is None else pathlib.Path(args.screenshots)
    if shots is not None:
        shots.mkdir(parents=True, exist_ok=True)
    runs = {"closed": [], "open": []}
    with tempfile.TemporaryDirectory(prefix="bench-dashboard-") as tmp, sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM)
        try:
            for i in range(args.pairs):
                for cond in ("closed", "open"):
                    folder = pathlib.Path(tmp) / f"{cond}{i}"
                    want_shot = shots if (cond == "open" and i == 0) else None
                    r = fly_once(args.scenario, folder, speed=args.speed,
                                 browser=browser if cond == "open" else None, shots=want_shot)
                    runs[cond].append(r)
                    mean, sd, p99 = _stats(r["periods_ms"])
                    print(f"{cond:6s} flight {i + 1}: {r['outcome']}; decision after frame 3 "
                          f"{', '.join('%.0f' % v for v in r['after_frame3_ms']) or '-'} ms; tick period "
                          f"{mean:.2f} ms, sd {sd:.2f} ms, p99 {p99:.2f} ms; frames sent {r['server']['frames_sent']}, "
                          f"drawn {r['frames_drawn']}, skipped {r['server']['frames_skipped']}; encode "
                          f"{r['server']['encode_s']:.2f} s; CPU {r['cpu_s']:.1f} s in {r['wall_s']:.0f} s",
                          flush=True)
                    if want_shot is not None:
                        replay_shot(folder, browser, shots / "operator-replay.png")
        finally:
            browser.close()

    def agg(cond):
        rs = runs[cond]
        dec = [v for r in rs for v in r["after_frame3_ms"]]
        periods = [v for r in rs for v in r["periods_ms"]]
        mean, sd, p99 = _stats(periods)
        frames = sum(r["server"]["frames_encoded"] for r in rs)
        enc = sum(r["server"]["encode_s"] for r in rs)
        return {"decision_ms": statistics.fmean(dec) if dec else None, "decisions": len(dec), "period_ms": mean,
                "jitter_ms": sd, "p99_ms": p99, "ticks": len(periods), "cpu_s": sum(r["cpu_s"] for r in rs),
                "wall_s": sum(r["wall_s"] for r in rs), "sent": sum(r["server"]["frames_sent"] for r in rs),
                "drawn": sum(r["frames_drawn"] for r in rs), "skipped": sum(r["server"]["frames_skipped"] for r in rs),
                "states": sum(r["server"]["states_sent"] for r in rs),
                "encode_ms": 1000.0 * enc / frames if frames else None, "ok": all(r["ok"] for r in rs)}

    c, o = agg("closed"), agg("open")

    def diff(a, b):
        return None if a in (None, 0) or b is None else 100.0 * (b - a) / a

    def f(v, fmt=".1f"):
        return "-" if v is None else format(v, fmt)

    d_dec, d_jit, d_p99 = diff(c["decision_ms"], o["decision_ms"]), diff(c["jitter_ms"], o["jitter_ms"]), \
        diff(c["p99_ms"], o["p99_ms"])
    lines = [
        "| dashboard | flights ok | decision after frame 3 (ms, mean of n) | tick period mean (ms) | tick jitter sd (ms) "
        "| tick p99 (ms) | ticks | process CPU (s) / wall (s) | frames sent / drawn / skipped | states sent "
        "| JPEG encode (ms/frame) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, a in (("closed (served, no browser)", c), ("open (headless chromium)", o)):
        lines.append(f"| {name} | {a['ok']} | {f(a['decision_ms'], '.0f')} (n={a['decisions']}) | {f(a['period_ms'], '.2f')} "
                     f"| {f(a['jitter_ms'], '.2f')} | {f(a['p99_ms'], '.2f')} | {a['ticks']} | {a['cpu_s']:.1f} / "
                     f"{a['wall_s']:.0f} | {a['sent']} / {a['drawn']} / {a['skipped']} | {a['states']} "
                     f"| {f(a['encode_ms'], '.2f')} |")
    verdict = all(v is not None and v < 5.0 for v in (d_dec, d_jit))
    lines += [
        "",
        f"Open vs closed: decision after frame 3 {f(d_dec, '+.1f')} %, tick jitter (sd) {f(d_jit, '+.1f')} %, "
        f"tick p99 {f(d_p99, '+.1f')} %. The issue asks for a difference under 5 %: "
        f"{'yes' if verdict else 'NOT on this run'}.",
        f"Scenario {args.scenario}, speed x{args.speed:g}, {args.pairs} pair(s) of flights, closed and open alternated. "
        "Tick times come from the flight log (the runner's Tick events), converted to wall milliseconds; the "
        "decision time is the vision's own `after_frame3` timing of each flight (one per flight: use --pairs for more).",
        "Timing figures need a quiet machine: the lead re-runs this command before quoting them.",
    ]
    text = "\n".join(lines)
    print(text)
    bench.record("dashboard", "python -m hilrig.bench dashboard " + " ".join(argv or sys.argv[1:]), text)
    return 0 if c["ok"] and o["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
