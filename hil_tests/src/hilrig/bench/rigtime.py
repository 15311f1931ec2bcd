"""Whether a rig flight ran in real time: simnano's own pacing, and the simulated Nano's clock
against the ground station's.

simnano paces the simulated ATmega328P to the wall clock; on a machine short of CPU it falls behind,
and the rig's world (the drone, the LIDAR's truth) and the firmware no longer agree on time: a trigger
then comes at the wrong distance and the flight says nothing about the product.

- simnano counts it itself: the most wall time it was ever behind its schedule, and how often it fell
  0.5 s behind and started counting again (``stats`` -> ``pacing``, kept in the Nano's folder as
  ``stats.json`` when the run stops). When that file is there it decides: at most
  :data:`MAX_BEHIND_S` behind, never resynchronised.
- The flight log says it from the ground: the Nano stamps every DISTANCE with its ``millis()``, the
  ground station logs when each arrived, and over any window of a few seconds the two clocks must
  advance alike. This also moves when the ground station reads its link late (its own threads
  short of CPU or of the GIL): it decides only for flights without simnano's figures, and is reported
  beside them otherwise.
"""

from __future__ import annotations

import json
import pathlib

WINDOW_S = 2.0          # s of ground time per rate estimate
MIN_RATE = 0.95         # the Nano's clock must advance at least this fast against the ground's, in every window
MIN_SAMPLES = 5         # DISTANCE messages a window needs to count
MAX_BEHIND_S = 0.1      # wall s simnano may fall behind its schedule (x0.95 of a 2 s window)
NANO_STATS = ("flight/rig/nano/stats.json", "rig/nano/stats.json")


def nano_clock_rates(log_path, window_s: float = WINDOW_S) -> list[float]:
    """The Nano's clock rate (Nano seconds per ground second) in consecutive windows of a flight log.

    Parameters
    ----------
    log_path : str or pathlib.Path
        A flight's ``flight.jsonl``.
    window_s : float
        Length of each window, ground seconds.

    Returns
    -------
    list of float
        One least-squares slope per window with at least :data:`MIN_SAMPLES` DISTANCE messages; empty
        when the log has none (or cannot be read).
    """
    pts = []
    try:
        with open(log_path, encoding="utf-8", errors="replace") as f:
            for line in f:
                try:
                    r = json.loads(line)
                except json.JSONDecodeError:
                    continue
                msg = r.get("message") if isinstance(r, dict) else None
                t = r.get("t") if isinstance(r, dict) else None
                if (r.get("kind") == "in" and isinstance(msg, dict) and msg.get("name") == "DISTANCE"
                        and isinstance(t, (int, float)) and t > 0 and isinstance(msg.get("time_ms"), int)):
                    pts.append((float(t), msg["time_ms"] / 1000.0))
    except OSError:
        return []
    rates = []
    if not pts:
        return rates
    start, end = pts[0][0], pts[-1][0]
    a = start
    while a < end:
        w = [(x, y) for x, y in pts if a <= x < a + window_s]
        if len(w) >= MIN_SAMPLES:
            mx = sum(x for x, _ in w) / len(w)
            my = sum(y for _, y in w) / len(w)
            sxx = sum((x - mx) ** 2 for x, _ in w)
            if sxx > 0:
                rates.append(sum((x - mx) * (y - my) for x, y in w) / sxx)
        a += window_s
    return rates


def simnano_pacing(flight_dir) -> dict | None:
    """simnano's pacing figures of a flight folder, ``{"behind_max": s, "resyncs": n}``, or None when
    the folder has none (an older flight, a run that did not stop cleanly, a malformed file)."""
    d = pathlib.Path(flight_dir)
    for rel in NANO_STATS:
        try:
            pacing = json.loads((d / rel).read_text()).get("pacing")
        except (OSError, ValueError, AttributeError):
            continue
        if (isinstance(pacing, dict) and isinstance(pacing.get("behind_max"), (int, float))
                and isinstance(pacing.get("resyncs"), int)):
            return {"behind_max": float(pacing["behind_max"]), "resyncs": pacing["resyncs"]}
    return None


def realtime_check(flight_dir) -> dict:
    """Whether the flight in ``flight_dir`` ran in real time.

    Returns
    -------
    dict
        ``realtime`` (bool); ``source``: "simnano" (its pacing decided: at most :data:`MAX_BEHIND_S`
        behind, no resynchronisation) or "log" (no pacing figures: every window's rate at least
        :data:`MIN_RATE`); ``behind_max_s`` and ``resyncs`` (None without simnano's figures);
        ``min_rate`` and ``windows``, the flight log's slowest window and how many there were.
    """
    d = pathlib.Path(flight_dir)
    log = d / "flight" / "flight.jsonl"
    if not log.exists():
        log = d / "flight.jsonl"
    rates = nano_clock_rates(log)
    low = min(rates) if rates else None
    out = {"min_rate": None if low is None else round(low, 3), "windows": len(rates)}
    pacing = simnano_pacing(d)
    if pacing is not None:
        return dict(out, realtime=pacing["behind_max"] <= MAX_BEHIND_S and pacing["resyncs"] == 0,
                    source="simnano", behind_max_s=round(pacing["behind_max"], 4), resyncs=pacing["resyncs"])
    return dict(out, realtime=bool(rates) and low >= MIN_RATE, source="log", behind_max_s=None, resyncs=None)


def describe(check: dict) -> str:
    """One phrase for a check that failed, e.g. for a campaign's reason."""
    if check.get("source") == "simnano":
        return (f"simnano fell {check['behind_max_s'] * 1000:.0f} ms behind the wall clock"
                + (f" and started counting again {check['resyncs']} times" if check["resyncs"] else "")
                + f" (at most {MAX_BEHIND_S * 1000:.0f} ms)")
    return (f"the simulated Nano's clock at x{check['min_rate']} of the ground's in its slowest {WINDOW_S:g} s, "
            f"under x{MIN_RATE:g}")


if __name__ == "__main__":
    import sys

    bad = 0
    for arg in sys.argv[1:]:
        res = realtime_check(arg)
        bad += not res["realtime"]
        pacing = (f"simnano at most {res['behind_max_s'] * 1000:.0f} ms behind, {res['resyncs']} resyncs; "
                  if res["source"] == "simnano" else "")
        print(f"{arg}: {'real time' if res['realtime'] else 'OUT OF REAL TIME'} ({pacing}the log's slowest window "
              f"x{res['min_rate']}, {res['windows']} windows)")
    sys.exit(1 if bad else 0)
