"""Whether a rig flight ran in real time: the simulated Nano's clock against the ground station's.

simnano paces the simulated ATmega328P to the wall clock; on a machine short of CPU it falls behind,
and the rig's world (the drone, the LIDAR's truth) and the firmware no longer agree on time: a trigger
then comes at the wrong distance and the flight says nothing about the product. The Nano stamps every
DISTANCE with its ``millis()``; the ground station logs when each arrived. Over any window of a few
seconds the two clocks must advance alike.
"""

from __future__ import annotations

import json
import pathlib

WINDOW_S = 2.0          # s of ground time per rate estimate
MIN_RATE = 0.95         # the Nano's clock must advance at least this fast against the ground's, in every window
MIN_SAMPLES = 5         # DISTANCE messages a window needs to count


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


def realtime_check(flight_dir) -> dict:
    """``{"realtime": bool, "min_rate": float | None, "windows": int}`` for a flight folder (its
    ``flight/flight.jsonl`` or ``flight.jsonl``): real time when every window's rate is at least
    :data:`MIN_RATE`."""
    d = pathlib.Path(flight_dir)
    log = d / "flight" / "flight.jsonl"
    if not log.exists():
        log = d / "flight.jsonl"
    rates = nano_clock_rates(log)
    low = min(rates) if rates else None
    return {"realtime": bool(rates) and low >= MIN_RATE, "min_rate": None if low is None else round(low, 3),
            "windows": len(rates)}


if __name__ == "__main__":
    import sys

    bad = 0
    for arg in sys.argv[1:]:
        res = realtime_check(arg)
        bad += not res["realtime"]
        print(f"{arg}: {'real time' if res['realtime'] else 'OUT OF REAL TIME'} (slowest window x{res['min_rate']}, "
              f"{res['windows']} windows)")
    sys.exit(1 if bad else 0)
