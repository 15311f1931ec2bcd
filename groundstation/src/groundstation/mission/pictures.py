"""Pictures of a flight: PNG input/output of frames (OpenCV), and the two figures of a flight folder
drawn with matplotlib (Agg backend, no display needed):

``trajectory.png``
    Top view in metres, x (the flight direction) to the right, y (left) up, equal scales: the true
    path when the flight was simulated (grey, wide, underneath), the path estimated from navdata
    (blue, drawn over it), the take-off point, the obstacles (simulation: the scenario's boxes; a
    real flight: where the LIDAR put the obstacle at each trigger), the triggers, the decision (an
    arrow toward the chosen side), SAFETY events and the goal line, each in the legend.
``timeseries.png``
    Against mission time: the LIDAR distance with the trigger thresholds and the TRIGGERs; the
    forward and sideways speeds (navdata, mission frame); the mission state as a coloured band.
"""

from __future__ import annotations

import pathlib

import cv2
import numpy as np

from ..errors import GroundStationError

WHITE, BLACK, GREY = (255, 255, 255), (0, 0, 0), (150, 150, 150)
BLUE, GREEN, RED, ORANGE, PURPLE = (200, 80, 0), (40, 160, 40), (30, 30, 220), (0, 140, 255), (160, 40, 160)

ESTIMATE_COLOUR = "#1f5fd0"
TRUTH_COLOUR = "#9a9a9a"
BOX_COLOURS = {"frontal": "#e6be00", "side": "#3c3c3c", "fixed": "#aa3228"}
# By the state's first word (BRAKE_FOR_GOAL is a BRAKE, HOLD_LINK a HOLD): new states get a colour.
STATE_COLOURS = {
    "PREFLIGHT": "#d9d9d9", "TAKEOFF": "#c6dbef", "CRUISE": "#9ecae1", "BRAKE": "#fdd0a2", "DECIDE": "#fdae6b",
    "SIDESTEP": "#a1d99b", "PASS": "#74c476", "REARM": "#bcbddc", "BACKOFF": "#fcbba1",
    "HOLD": "#f0e68c", "HOVER": "#f0f0f0", "LAND": "#fb6a4a", "DONE": "#bdbdbd", "EMERGENCY": "#a50f15",
    "RETURN": "#c7e9c0",   # RETURN_TO_LINE: sideways back to the take-off line
    "BACK": "#e5f5e0",     # BACK_TO_LANE: back to the lane flown past the last obstacle
    "SLIDE": "#dadaeb",    # SLIDE_CLEAR: sideways clear of what the camera's cruise watch saw
}


def state_colour(state: str) -> str:
    """The band colour of a mission state (by its first word), grey for an unknown one."""
    return STATE_COLOURS.get(state, STATE_COLOURS.get(str(state).split("_")[0], "#cccccc"))


def write_png(path, image) -> None:
    if not cv2.imwrite(str(path), image):
        raise GroundStationError(f"cannot write {path}")


def read_png(path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise GroundStationError(f"cannot read the picture {path}")
    return image


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)   # files only: no display on a field laptop's ssh session
    from matplotlib.figure import Figure

    return Figure


def _save(fig, path) -> pathlib.Path:
    path = pathlib.Path(path)
    try:
        fig.savefig(path, dpi=110)
    except OSError as exc:
        raise GroundStationError(f"cannot write {path}: {exc.strerror or exc}") from None
    return path


def trajectory_figure(mission_path, *, truth=(), world=None, events=(), config=None):
    """The trajectory figure (a matplotlib ``Figure``); see :func:`trajectory`."""
    from matplotlib.patches import Rectangle

    Figure = _pyplot()
    world = world or {}
    sx, sy = world.get("start", (0.0, 0.0))
    est = np.array([(x + sx, y + sy) for _, x, y, _ in mission_path], float).reshape(-1, 2)
    tru = np.array([(x, y) for _, x, y in truth], float).reshape(-1, 2)
    fig = Figure(figsize=(10, 5.2))
    ax = fig.add_subplot(1, 1, 1)
    roles_shown = set()
    for b in world.get("boxes", ()):
        (x0, y0), (x1, y1) = b["lo"], b["hi"]
        role = b.get("role", "obstacle")
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color=BOX_COLOURS.get(role, "#969696"), alpha=0.85,
                               label=None if role in roles_shown else f"obstacle ({role})", zorder=1))
        roles_shown.add(role)
    goal_x = world.get("goal_x")
    if goal_x is None and config is not None:
        goal_x = sx + config.goal_m
    if goal_x is not None:
        ax.axvline(goal_x, color="#28a028", lw=2, label="goal line", zorder=1)
    if len(tru) > 1:
        ax.plot(tru[:, 0], tru[:, 1], color=TRUTH_COLOUR, lw=5, alpha=0.6, solid_capstyle="round",
                label="true path (simulator)", zorder=2)
    if len(est) > 1:
        ax.plot(est[:, 0], est[:, 1], color=ESTIMATE_COLOUR, lw=1.6, label="estimated path (navdata)", zorder=4)
    ax.plot([sx], [sy], "o", color="#28a028", ms=9, mec="black", label="take-off point", zorder=5)
    shown = set()

    def once(name):
        if name in shown:
            return None
        shown.add(name)
        return name

    offset = config.lidar_offset_m if config is not None else 0.15
    for ev in events:
        what, data = ev.get("what"), ev.get("data") or {}
        if what == "trigger" and "x" in data:
            p = (data["x"] + sx, data["y"] + sy)
            ax.plot(*p, "o", color="#ff8c00", ms=7, label=once("TRIGGER (where the drone was)"), zorder=6)
            if not world.get("boxes") and "measured_cm" in data:
                ob = (p[0] + offset + data["measured_cm"] / 100.0, p[1])
                ax.plot(*ob, "s", color="#a028a0", ms=7, label=once("obstacle seen by the LIDAR"), zorder=6)
        elif what == "decision" and data.get("side") in ("left", "right") and len(est):
            stop = est[-1]
            for (_, x, y, state) in mission_path:
                if state in ("DECIDE", "SIDESTEP"):
                    stop = (x + sx, y + sy)
                    break
            dy = 0.8 if data["side"] == "left" else -0.8
            ax.annotate("", xy=(stop[0], stop[1] + dy), xytext=(stop[0], stop[1]), zorder=7,
                        arrowprops={"arrowstyle": "-|>", "color": "#dc1e1e", "lw": 2})
            ax.plot([], [], color="#dc1e1e", lw=2, label=once(f"decision: {data['side']}"))
        elif what == "safety" and len(mission_path):
            t = ev.get("t") or 0.0
            near = min(mission_path, key=lambda r: abs(r[0] - t))
            ax.plot(near[1] + sx, near[2] + sy, "x", color="#dc1e1e", ms=10, mew=2, label=once("SAFETY stop"),
                    zorder=7)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x, forward (m)")
    ax.set_ylabel("y, left (m)")
    ax.set_title("flight seen from above" + (" (world frame of the simulation)" if world.get("boxes") else
                                             " (from the take-off point)"))
    ax.grid(True, color="#e6e6e6")
    ax.legend(loc="upper left", fontsize=8, framealpha=0.9)
    fig.tight_layout()
    return fig


def trajectory(path, mission_path, *, truth=(), world=None, events=(), config=None, scale_px=None) -> pathlib.Path:
    """Draw the flight's top view into ``path`` (PNG).

    Parameters
    ----------
    mission_path : sequence of (t, x, y, state)
        Estimated positions, mission frame (metres from the take-off point).
    truth : sequence of (t, x, y)
        True positions, world frame (simulation).
    world : dict, optional
        ``{"start": (x, y), "goal_x": x, "boxes": [{"lo": (x, y), "hi": (x, y), "role": str}], "room": (lo, hi)}``.
    events : sequence of dict
        Log records (``what`` trigger/decision/safety) with their data.
    config : MissionConfig, optional
        For the goal (real flight) and the LIDAR's offset.
    scale_px : ignored
        Kept for callers of the former OpenCV drawing.
    """
    return _save(trajectory_figure(mission_path, truth=truth, world=world, events=events, config=config), path)


def timeseries_figure(series):
    """The time-series figure of a :class:`~groundstation.mission.export.FlightSeries`; see :func:`timeseries`."""
    Figure = _pyplot()
    fig = Figure(figsize=(11, 7.5))
    axes = fig.subplots(3, 1, sharex=True, gridspec_kw={"height_ratios": [3, 2, 0.7]})
    ax_d, ax_v, ax_s = axes
    d = series.distance
    if len(d):
        ax_d.plot(d[:, 0], d[:, 1], color="#1f5fd0", lw=1.2, label="LIDAR distance (filtered)")
    label = "trigger thresholds " + " / ".join(str(cm) for cm in series.thresholds) + " cm"
    for i, cm in enumerate(series.thresholds):
        ax_d.axhline(cm, color="#ff8c00", lw=0.9, ls="--", label=label if i == 0 else None)
    for n, (t, index, measured_cm) in enumerate(series.triggers):
        ax_d.axvline(t, color="#dc1e1e", lw=0.8, alpha=0.6)
        ax_d.plot(t, measured_cm, "v", color="#dc1e1e", ms=8, label="TRIGGER" if n == 0 else None)
        ax_d.annotate(str(index), xy=(t, measured_cm), xytext=(3, 6), textcoords="offset points", fontsize=8,
                      color="#dc1e1e")
    ax_d.set_ylabel("distance ahead (cm)")
    if len(d):
        top = float(np.percentile(d[:, 1], 95)) if len(d) > 5 else float(d[:, 1].max())
        ax_d.set_ylim(0, max(top, max(series.thresholds, default=150)) * 1.15)
    ax_d.legend(loc="upper right", fontsize=8)
    ax_d.grid(True, color="#e6e6e6")
    v = series.velocity
    if len(v):
        ax_v.plot(v[:, 0], v[:, 1], color="#1f5fd0", lw=1.2, label="forward (x)")
        ax_v.plot(v[:, 0], v[:, 2], color="#2ca02c", lw=1.2, label="sideways (y, left +)")
    ax_v.axhline(0, color="black", lw=0.6)
    ax_v.set_ylabel("speed (m/s)")
    ax_v.legend(loc="upper right", fontsize=8)
    ax_v.grid(True, color="#e6e6e6")
    end = series.end_t if series.end_t is not None else (series.states[-1][0] if series.states else 0.0)
    span = max(end - (series.states[0][0] if series.states else 0.0), 1e-9)
    seen = {}
    for i, (t, state) in enumerate(series.states):
        t1 = series.states[i + 1][0] if i + 1 < len(series.states) else max(end, t)
        patch = ax_s.axvspan(t, t1, color=state_colour(state), lw=0)
        seen.setdefault(state, patch)
        if t1 - t > 0.07 * span:
            ax_s.text((t + t1) / 2, 0.5, state, ha="center", va="center", fontsize=7)
    ax_s.legend(list(seen.values()), list(seen), loc="upper center", bbox_to_anchor=(0.5, -0.9), ncol=min(len(seen), 8),
                fontsize=7, frameon=False)
    ax_s.set_yticks([])
    ax_s.set_ylabel("state")
    ax_s.set_xlabel("mission time (s)")
    fig.suptitle(f"flight {series.folder.name}: distance, speed, state")
    fig.tight_layout()
    return fig


def timeseries(path, series) -> pathlib.Path:
    """Draw :func:`timeseries_figure` of ``series`` into ``path`` (PNG)."""
    return _save(timeseries_figure(series), path)
