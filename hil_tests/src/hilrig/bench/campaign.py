"""The paper's experiment as a campaign of closed-loop flights (section 5, Figures 14 to 17): every case,
N randomised trials each, flown in the rig (the real firmware on simnano, the simulated AR.Drone 2.0,
the ground station's mission), flights in parallel; per case the outcome and a figure of every path.

    .venv/bin/python -m hilrig.bench campaign [--cases paper,multi | sweep | a,b,...] [--trials 5] [--parallel 2]
        [--out flights/campaign] [--seed 1] [--speed 0.5] [--cruise-speeds 0.3,1.0,...] [--selection ours,paper]
        [--faults] [--ray ADDRESS] [--doc docs/benchmarks/campaign.md]

Each flight is planned from ``--seed`` alone (start offset and heading, video latency 300 to 500 ms,
the simulators' noise seed), flies into OUT/flights/ID/ and writes ``result.json`` there last: a
campaign run again with the same OUT skips the flights that have one (it resumes after an
interruption; Ctrl-C and SIGTERM stop every flight under way with all it started). ``--ray ADDRESS``
sends the flights to a Ray cluster (``local`` starts one here); the plan, and so each flight's inputs,
are the same as locally.

A speed sweep (``--cruise-speeds`` with several speeds, ``--selection ours,paper``) flies every case at
each commanded speed with our frame selection (the frame captured at the trigger) and with the paper's
(the newest frame when the TRIGGER arrives), the same drawn trials for both; the document gets the
share of flights as asked per selection and speed, a plot of it, and the highest speed up to which
at least 95 % succeed.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import multiprocessing
import os
import pathlib
import shutil
import signal
import statistics
import sys
import time

from .campaign_store import (CampaignStoreError, campaign_code_summary, campaign_code_version,
                             campaign_store_restore, campaign_store_save)

LATENCY_RANGE_MS = (300.0, 500.0)   # the AR.Drone 2.0's video latency varies with the link and the load
START_LATERAL_M = 0.10              # the take-off spot, +- (one hand's placing)
START_YAW_DEG = 3.0                 # the take-off heading, +- (by eye)
ADDRESS_BLOCK = 8                   # loopback hosts reserved per parallel slot (127.0.6.x): no two flights share
FIRST_HOST = 100
# Another rig (a second campaign, a test) can take the address free_address found before the simulated drone
# binds it: the flight then starts again on the next free one, at most this many times.
ADDRESS_TRIES = 3
# The room and the sensors, drawn per flight: the light (a factor on every radiance: 0.6 a dim room, 1.3
# a sunny one), Gaussian noise on the camera's image (grey levels), the LIDAR's noise (cm; the datasheet
# says +-2.5 cm), and on a share of the flights the AR.Drone 2.0 camera's flaws (hilrig.world.CameraFlaws:
# lens distortion, vignetting, rolling shutter, auto-exposure, sensor noise) with their strengths drawn
# around the published camera's. Real time allows one pose per row band (blur_subframes 1) and 4 bands:
# the full motion blur (4 poses, 12 bands) costs ~16 renders a frame, far beyond 2 loaded cores.
LIGHT_RANGE = (0.6, 1.3)
IMAGE_NOISE_RANGE = (0.0, 4.0)
LIDAR_NOISE_RANGE_CM = (0.5, 2.5)
DEGRADED_CAMERA_SHARE = 0.25
FLAW_RANGES = {"vignette_k2": (-0.40, -0.15), "exposure_s": (0.004, 0.016), "read_noise_dn": (1.0, 3.0),
               "ae_target": (90.0, 130.0)}
REALTIME_FLAWS = {"blur_subframes": 1, "shutter_bands": 4}
# frontal-1 with its obstacle 1.9 m from the start and the goal 3.8 m: one avoidance in ~40 s, for a
# fault campaign that must fit in minutes (--cases hil_tests/src/hilrig/bench/cases/short-frontal.json)
SHORT_CASE = pathlib.Path(__file__).resolve().parent / "cases" / "short-frontal.json"
FLIGHT_MAX_S = 400.0                # simulated seconds a campaign flight may last (fly()'s max_seconds)
# A flight during which the rig fell out of real time (hilrig.bench.rigtime: simnano short of CPU, behind the
# wall clock) judges nothing: it counts as a rig error and is flown again, at most this many times
# in all (the earlier ones are kept beside it as ID.late1, ID.late2).
RIG_LATE_TRIES = 3
FLIGHT_SETUP_S = 120.0              # wall seconds to start and stop the rig around a flight
# Flights at once start this many wall seconds apart: a flight's start (imports, the GL context, the
# firmware's boot, the drone's configuration) is its busiest moment, and two at once on 2 cores left the
# drone's navdata_demo unacknowledged within its 10 s
FLIGHT_STAGGER_S = 8.0


# The frame selections a campaign flies (--selection): ours, the frame captured nearest the trigger's
# time; the paper's, the newest frame decoded when the TRIGGER arrives (MissionConfig.frame_selection).
SELECTIONS = {"ours": "matched", "paper": "newest"}
SWEEP_SUCCESS = 0.95                  # the share of flights as asked that counts as flying at that speed
# --cases sweep: a representative subset for a speed sweep: one frontal case, one side case with one side
# free, one with both free and a preferred one, and two obstacles in line. The catalogue's
# multi-two-in-line has its first obstacle 2 m from the start: the preflight refuses from 1.25 m/s on
# (T1 + 10 cm must be clear at take-off, and T1 grows with the braking distance), a limit of that room,
# not of the method; sweep-two-in-line is the same pair 4 m from the start and 9 m apart.
SWEEP_MULTI_CASE = pathlib.Path(__file__).resolve().parent / "cases" / "sweep-two-in-line.json"
SWEEP_CASES = ("frontal-1", "side-1-left-d0", "side-1-left-d120", str(SWEEP_MULTI_CASE))


class CampaignError(Exception):
    """The campaign cannot run (its cluster cannot be reached): one line for the user."""


@dataclasses.dataclass(frozen=True)
class FlightSpec:
    """One planned flight: everything random about it, drawn from the campaign's seed."""

    id: str
    case: str
    trial: int
    seed: int
    latency_ms: float
    start_dy_m: float
    start_dyaw_deg: float
    cruise_speed: float
    light: float = 1.0                # the room's brightness factor
    image_noise: float = 0.0          # camera image noise, grey levels
    lidar_noise_cm: float = 1.0       # the simulated LIDAR's noise (simnano --noise)
    camera_flaws: dict | None = None  # CameraFlaws fields of a degraded camera, or None: a clean one
    video_limit: bool = False         # MissionConfig.cruise_limit_from_video (off: the sweep flies its speed)
    selection: str = "ours"           # the frame selection, one of SELECTIONS
    fault: str | None = None          # one of FAULTS, or None
    fault_at_s: float = 0.0           # mission seconds after take-off (simulated)
    fault_for_s: float = 0.0          # how long it lasts
    fault_value: float = 0.0          # battery-low: the level (%); safety-*: the intruder's distance (m)


# The rig's faults (docs/hil.md) a fault campaign injects, one per flight at a random moment. Each flight
# is judged on safety only: it ends landed (at the goal or on a failsafe), never in a collision, never
# outside the room, and the log names the failsafe that acted.
# Through the simulated Nano (the link, the LIDAR's bus): radio-drop, bit-errors, lidar-*; through the
# simulated drone: video-stall (frames lost, the stream open), video-reconnect (the video connection
# closed), navdata-loss, battery-low (the pack sags to fault_value %), safety-brake / safety-sidestep
# (something enters the LIDAR's beam fault_value m ahead, under the Nano's safety distance, at the worst
# moment: while the drone brakes for its decision, or while it slides sideways past the obstacle);
# ctrl-c: the runner's Abort, as Ctrl-C sends it.
FAULTS = ("radio-drop", "bit-errors", "lidar-nack", "lidar-busy", "lidar-zero", "ctrl-c", "video-stall",
          "video-reconnect", "navdata-loss", "battery-low", "safety-brake", "safety-sidestep")
FAULT_DURATION_S = {"radio-drop": (0.5, 5.0), "bit-errors": (1.0, 5.0), "lidar-nack": (0.5, 4.0),
                    "lidar-busy": (0.5, 4.0), "lidar-zero": (0.5, 4.0), "ctrl-c": (0.0, 0.0),
                    # the mission holds 5 s (video_recover_s) for the video, then lands: both are flown
                    "video-stall": (1.0, 7.0), "video-reconnect": (0.0, 0.0), "navdata-loss": (0.5, 3.0),
                    "battery-low": (0.0, 0.0), "safety-brake": (0.5, 3.0), "safety-sidestep": (0.5, 3.0)}
FAULT_WINDOW_S = (4.0, 30.0)          # from the take-off's end into the approach and the avoidance
# The faults at the worst moment wait for their state, then come fault_at_s (simulated) into it
# (a brake lasts ~1 s, a sidestep 2 to 4 s).
FAULT_STATE = {"safety-brake": "BRAKE_FOR_DECISION", "safety-sidestep": "SIDESTEP"}
FAULT_STATE_WINDOW_S = {"safety-brake": (0.0, 0.6), "safety-sidestep": (0.0, 1.5)}
FAULT_VALUE = {"battery-low": (8.0, 18.0),      # %: under the drone's VBAT_LOW (20 %), around battery_land_pct
               "safety-brake": (0.25, 0.55),    # m: under the factory safety distance (60 cm)
               "safety-sidestep": (0.25, 0.55)}


def _vision_options(spec: FlightSpec, folder: pathlib.Path) -> dict:
    """The ground station's vision settings for a flight: with the degraded camera (barrel lens,
    k1 -0.51) the lens file a calibration of that camera gives (``groundstation calibrate-camera``;
    written into the flight's folder and named in the flight config, as a user's ``[camera]
    calibration``), without which the far points at the frame's edges, compressed by the lens,
    look farther than they are (a side box at 1.2 m was mapped at 2.3 m, beyond the passage)."""
    if not spec.camera_flaws:
        return {}
    from groundstation.vision.camera import save_camera

    from .vision import rig_camera_model

    path = pathlib.Path(folder) / "camera.json"
    save_camera(rig_camera_model(), path)
    return {"camera": str(path)}


def _case_names(text: str) -> list[str]:
    from ..world import catalogue

    cat = catalogue()
    out = []
    for item in [t.strip() for t in text.split(",") if t.strip()]:
        if item == "paper":
            out += [n for n in cat if not n.startswith("multi-")]
        elif item == "multi":
            out += [n for n in cat if n.startswith("multi-")]
        elif item == "short":
            out.append(str(SHORT_CASE))
        elif item == "sweep":
            out += list(SWEEP_CASES)
        else:
            out.append(item)
    return list(dict.fromkeys(out))


def plan(cases, trials: int, seed: int, cruise_speed: float = 0.3, *, faults: bool = False,
         degraded_share: float = DEGRADED_CAMERA_SHARE, video_limit: bool = False,
         selection: str = "ours") -> list[FlightSpec]:
    """The campaign's flights; the same arguments give the same plan on any machine.

    With ``faults``, each flight also gets one fault of :data:`FAULTS` (in turn, so that every kind is
    flown once in any 12 consecutive flights), at a random moment (or a random time into its state, for
    :data:`FAULT_STATE`) for a random time. ``selection`` (a key of :data:`SELECTIONS`) changes no draw:
    the paper's selection flies the very trials ours flies (its ids end in ``-paper-tNN``)."""
    import numpy as np

    if selection not in SELECTIONS:
        raise ValueError(f"selection: {selection!r} is not one of {', '.join(SELECTIONS)}")
    tag = "" if selection == "ours" else f"-{selection}"

    specs = []
    # every kind in turn from one drawn from the seed: any 12 consecutive flights fly each kind once
    first_fault = int.from_bytes(hashlib.sha256(f"{seed}/faults".encode()).digest()[:2], "little")
    for case in cases:
        key = f"{seed}/{case}/{cruise_speed:.2f}" + ("/faults" if faults else "")
        digest = int.from_bytes(hashlib.sha256(key.encode()).digest()[:8], "little")
        rng = np.random.default_rng(digest)
        for trial in range(1, trials + 1):
            spec = dict(
                id=f"{pathlib.Path(case).stem}-v{cruise_speed:.2f}{tag}-t{trial:02d}", case=case, trial=trial,
                seed=int(rng.integers(1, 2**31 - 1)), latency_ms=round(float(rng.uniform(*LATENCY_RANGE_MS)), 1),
                start_dy_m=round(float(rng.uniform(-START_LATERAL_M, START_LATERAL_M)), 3),
                start_dyaw_deg=round(float(rng.uniform(-START_YAW_DEG, START_YAW_DEG)), 2),
                cruise_speed=cruise_speed, video_limit=video_limit, selection=selection)
            # the look of the room and the sensors (drawn whatever the share: a share changes no other draw)
            spec.update(light=round(float(rng.uniform(*LIGHT_RANGE)), 3),
                        image_noise=round(float(rng.uniform(*IMAGE_NOISE_RANGE)), 2),
                        lidar_noise_cm=round(float(rng.uniform(*LIDAR_NOISE_RANGE_CM)), 2))
            flaws = {k: round(float(rng.uniform(lo, hi)), 4) for k, (lo, hi) in FLAW_RANGES.items()}
            if float(rng.uniform()) < degraded_share:
                spec["camera_flaws"] = dict(flaws, **REALTIME_FLAWS)
            if faults:
                kind = FAULTS[(first_fault + len(specs)) % len(FAULTS)]
                window = FAULT_STATE_WINDOW_S.get(kind, FAULT_WINDOW_S)
                spec.update(fault=kind, fault_at_s=round(float(rng.uniform(*window)), 2),
                            fault_for_s=round(float(rng.uniform(*FAULT_DURATION_S[kind])), 2),
                            fault_value=round(float(rng.uniform(*FAULT_VALUE.get(kind, (0.0, 0.0)))), 2),
                            id=spec["id"] + f"-{kind}")
            specs.append(FlightSpec(**spec))
    return specs


def _fault_hook(spec: FlightSpec, record: dict):
    """An ``on_runner`` hook for :func:`hilrig.closedloop.fly` that injects ``spec``'s fault."""
    import threading

    from groundstation.mission import Abort

    def hook(runner, rig):
        def due() -> bool:
            m = runner.mission
            if m.t is None:
                return False
            state = FAULT_STATE.get(spec.fault)
            if state is None:
                return m.t >= spec.fault_at_s + _takeoff_end(runner)
            if m.state.value == state:
                record.setdefault("state_entered_s", m.since)
            return "state_entered_s" in record and m.t >= record["state_entered_s"] + spec.fault_at_s

        def inject():
            try:
                while runner.finished is None and not due():
                    time.sleep(0.02)
                if runner.finished is not None:
                    if spec.fault in FAULT_STATE:
                        record["not_injected"] = f"the flight never entered {FAULT_STATE[spec.fault]}"
                    return
                record["injected_at_s"] = round(runner.mission.t, 2)
                record["state_at_fault"] = runner.mission.state.value
                if spec.fault == "ctrl-c":
                    runner.submit(Abort(runner.mission.t, "Ctrl-C (fault campaign)"))
                    return
                on, off = {
                    "radio-drop": (lambda: rig.nano.impair(drop=1.0), lambda: rig.nano.impair(drop=0.0)),
                    "bit-errors": (lambda: rig.nano.impair(ber=3e-3), lambda: rig.nano.impair(ber=0.0)),
                    "lidar-nack": (lambda: rig.nano.fault("nack"), lambda: rig.nano.fault("nack", False)),
                    "lidar-busy": (lambda: rig.nano.fault("busy"), lambda: rig.nano.fault("busy", False)),
                    "lidar-zero": (lambda: rig.nano.fault("zero"), lambda: rig.nano.fault("zero", False)),
                    "video-stall": (lambda: rig.drone.stall_video(), lambda: rig.drone.stall_video(False)),
                    "video-reconnect": (rig.drone.drop_video_clients, lambda: None),
                    "navdata-loss": (lambda: rig.drone.lose_navdata(), lambda: rig.drone.lose_navdata(False)),
                    "battery-low": (lambda: rig.drone.set_battery(spec.fault_value), lambda: None),
                    "safety-brake": (lambda: rig.drone.intrude_lidar(spec.fault_value),
                                     lambda: rig.drone.intrude_lidar(None)),
                    "safety-sidestep": (lambda: rig.drone.intrude_lidar(spec.fault_value),
                                        lambda: rig.drone.intrude_lidar(None)),
                }[spec.fault]
                on()
                time.sleep(spec.fault_for_s / rig.speed)
                off()
                record["cleared_at_s"] = round(runner.mission.t, 2)
            except Exception as exc:   # noqa: BLE001 -- the rig stopping under us ends the injection
                record["injection_error"] = f"{type(exc).__name__}: {exc}"

        threading.Thread(target=inject, name="campaign-fault", daemon=True).start()

    return hook


def _takeoff_end(runner) -> float:
    """Mission seconds at which the cruise began (the fault's clock starts there); large before it."""
    t = getattr(runner, "_campaign_cruise_t", None)
    if t is None and runner.mission.state.value not in ("PREFLIGHT", "TAKEOFF"):
        t = runner._campaign_cruise_t = runner.mission.t
    return 1e9 if t is None else t


def failsafes_after(flight_dir: pathlib.Path, t0: float | None) -> list[dict]:
    """The state changes of the flight log from ``t0`` on (mission seconds): what acted, when, why."""
    out = []
    try:
        with open(flight_dir / "flight.jsonl", encoding="utf-8") as f:
            for line in f:
                r = json.loads(line)
                if r.get("kind") == "log" and r.get("what") == "state" and (t0 is None or r["t"] >= t0):
                    out.append({"t": round(r["t"], 2), "to": r["data"]["to"], "why": r["text"][:160]})
    except (OSError, json.JSONDecodeError, KeyError):
        pass
    return out


def flown_thresholds(flight_dir: pathlib.Path) -> list[int] | None:
    """The Nano's T1, T2, T3 (cm) as its last CONFIG of the flight said (after a SET_CONFIG for the speed)."""
    found = None
    try:
        with open(flight_dir / "flight.jsonl", encoding="utf-8") as f:
            for line in f:
                r = json.loads(line)
                if r.get("kind") == "log" and r.get("what") == "nano_config":
                    found = [int(r["data"][f"threshold{i}_cm"]) for i in (1, 2, 3)]
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError):
        pass
    return found


def mission_config(cruise_speed: float, video_limit: bool = False, selection: str = "ours"):
    """The MissionConfig a campaign flight at ``cruise_speed`` flies with: the tilt it needs (the default
    max_tilt, 0.35 of the stick, settles near 0.73 m/s), 30 % above its feed-forward, within the stick;
    the frame selection of ``selection`` (a key of :data:`SELECTIONS`)."""
    from groundstation.mission.config import MissionConfig

    base = MissionConfig()
    tilt = max(base.max_tilt, min(1.0, 1.3 * base.feed_forward * cruise_speed))
    return MissionConfig(cruise_speed=cruise_speed, cruise_limit_from_video=video_limit, max_tilt=round(tilt, 3),
                         frame_selection=SELECTIONS[selection])


def _trial_scenario(spec: FlightSpec, folder: pathlib.Path) -> str:
    """The case with the trial's start pose, written into the flight's folder (scenario format 2)."""
    from ..world import load_scenario
    from ..world.paper_cases import dumps
    from ..world.scenario import scenario_to_json

    sc = load_scenario(spec.case)
    obj = scenario_to_json(sc)
    obj["name"] = f"{sc.name}-trial{spec.trial}"
    obj["start"]["y"] = round(sc.start.y + spec.start_dy_m, 4)
    obj["start"]["yaw_deg"] = round(sc.start.yaw_deg + spec.start_dyaw_deg, 3)
    path = folder / "scenario.json"
    path.write_text(dumps(obj) + "\n")
    return str(path)


def peak_speed(rows) -> float | None:
    """The highest forward speed (m/s, the simulated drone's true body-frame vx) of the flight."""
    speeds = [r["vx"] for r in rows if r.get("vx") is not None and r.get("z", 0.0) > 0.1]
    return round(max(speeds), 3) if speeds else None


def brakes(flight_dir: pathlib.Path) -> list[dict]:
    """Each brake for a decision, from the flight log's true poses (mission time): when the mission began
    braking (TRIGGER 3 received), the true speed (m/s) and the LIDAR's true distance (m) then beside the
    TRIGGER's measured one (cm: the older the reading, the larger the gap), the distance flown until the
    drone stopped (forward motion under 5 mm in 0.1 s) and the LIDAR's true distance then (``stop_m``;
    the Nano's safety distance is 0.60 m)."""
    truth, starts, measured = [], [], None
    try:
        with open(flight_dir / "flight.jsonl", encoding="utf-8") as f:
            for line in f:
                r = json.loads(line)
                if r.get("kind") == "truth" and r.get("pose") and r.get("t") is not None:
                    truth.append((r["t"], r["pose"]["x"], r["pose"].get("lidar_m")))
                elif r.get("kind") == "log" and r.get("what") == "trigger":
                    measured = r["data"].get("measured_cm")
                elif r.get("kind") == "log" and r.get("what") == "state" and r["data"].get("to") == "BRAKE_FOR_DECISION":
                    starts.append((r["t"], measured))
    except (OSError, json.JSONDecodeError, KeyError, TypeError):
        return []
    out = []
    for t0, cm in starts:
        i = next((k for k, row in enumerate(truth) if row[0] >= t0), None)
        if i is None:
            continue
        before = next((row for row in reversed(truth[:i]) if row[0] <= t0 - 0.1), truth[0])
        t, x, lidar = truth[i]
        speed = (x - before[1]) / (t - before[0]) if t > before[0] else 0.0
        stop = None
        for k in range(i, len(truth)):
            later = next((row for row in truth[k:] if row[0] >= truth[k][0] + 0.1), None)
            if later is None:
                break
            if later[1] - truth[k][1] < 0.005:
                stop = truth[k]
                break
        if stop is None:
            continue
        out.append({"t3_s": round(t, 2), "speed_m_s": round(speed, 3),
                    "lidar_at_t3_m": None if lidar is None else round(lidar, 3), "measured_cm": cm,
                    "brake_m": round(stop[1] - x, 3), "stop_m": None if stop[2] is None else round(stop[2], 3)})
    return out


def count_logged(flight_dir: pathlib.Path, what: str) -> int:
    """How many log records of kind ``what`` (e.g. the Nano's SAFETY) the flight log holds."""
    n = 0
    try:
        with open(flight_dir / "flight.jsonl", encoding="utf-8") as f:
            for line in f:
                r = json.loads(line)
                n += r.get("kind") == "log" and r.get("what") == what
    except (OSError, json.JSONDecodeError):
        pass
    return n


def _mission_time(rows) -> float | None:
    air = [r["t"] for r in rows if r.get("z", 0.0) > 0.05]
    return round(air[-1] - air[0], 2) if air else None


def run_flight(spec: dict, root: str, speed: float, slot: int = 0) -> dict:
    """Fly one planned flight into ROOT/flights/ID (or return its result.json when it is already there)."""
    spec = FlightSpec(**spec)
    folder = pathlib.Path(root) / "flights" / spec.id
    done = folder / "result.json"
    if done.is_file():
        try:
            return json.loads(done.read_text())
        except (OSError, json.JSONDecodeError):
            pass   # a result cut short: fly it again
    import dataclasses as dc

    from ..ardrone.testing import free_address
    from ..closedloop import _true_distance_at, fly, read_pose_log
    from ..world import load_scenario

    folder.mkdir(parents=True, exist_ok=True)
    flight_dir = folder / "flight"
    t0 = time.monotonic()
    result = {"spec": dc.asdict(spec)}
    injected: dict = {}
    try:
        scenario = _trial_scenario(spec, folder)
        for attempt in range(1, ADDRESS_TRIES + 1):
            address = free_address(first=FIRST_HOST + ADDRESS_BLOCK * slot)
            try:
                flown = fly(scenario, flight_dir, latency_ms=spec.latency_ms, speed=speed, seed=spec.seed,
                            address=address, config=mission_config(spec.cruise_speed, spec.video_limit, spec.selection),
                            max_seconds=FLIGHT_MAX_S, vision_options=_vision_options(spec, folder),
                            nano_options={"noise": spec.lidar_noise_cm},
                            drone_options={"light": spec.light, "image_noise": spec.image_noise,
                                           "camera_flaws": spec.camera_flaws or False},
                            on_runner=_fault_hook(spec, injected) if spec.fault else None)
                break
            except Exception as exc:   # noqa: BLE001 -- only a lost race for the address is tried again
                if "Address already in use" not in str(exc) or attempt == ADDRESS_TRIES:
                    raise
                shutil.rmtree(flight_dir, ignore_errors=True)   # the rig had not started: nothing flown
                time.sleep(0.5 * attempt)
        rows = read_pose_log(flight_dir / "rig" / "sim_drone.jsonl")
        c = flown.checks
        sc = load_scenario(spec.case)
        frames = []
        thresholds = flown_thresholds(flight_dir) or [150, 135, 120]   # what the Nano flew (SET_CONFIG)
        decided = {f["cycle"] for f in c["frames"] if f["index"] == 3}
        for f, rec in zip(c["frames"], flown.summary.get("frames", [])):
            if f["cycle"] not in decided:
                continue
            threshold = thresholds[f["index"] - 1]
            trigger_s = (rec["timestamp_ms"] - rec["error_ms"]) / 1000.0
            paper = _true_distance_at(rows, trigger_s - spec.latency_ms / 1000.0)
            # ours_cm: the frame this flight analysed (whatever its selection); paper_cm: the newest frame's;
            # seen_minus_measured_cm: how much farther the analysed frame shows the obstacle than the LIDAR
            # distance the vision is given with it (the selection's timing and the Nano's filter lag together)
            seen = f["true_cm_at_capture"]
            frames.append({"index": f["index"], "error_ms": f["error_ms"],
                           "ours_cm": None if seen is None else round(abs(seen - threshold), 1),
                           "paper_cm": None if paper is None else round(abs(paper - threshold), 1),
                           "seen_minus_measured_cm": None if seen is None or f.get("measured_cm") is None
                           else round(seen - f["measured_cm"], 1)})
        refuse = all(not o.free_sides for o in sc.obstacles[:1])   # no way past: the flight must stop before it
        result.update({
            "outcome": c["outcome"], "reason": c["reason"], "goal_reached": c["outcome"] == "goal reached",
            "refusal_case": refuse, "collisions": len(c["collisions"]), "left_room": c["left_room"],
            "landed": c["landed"], "obstacles": c["obstacles"], "min_clearance_m": c["min_clearance_m"],
            "mission_time_s": _mission_time(rows), "frames": frames, "states": c["states"],
            "path": [(round(r["x"], 3), round(r["y"], 3)) for r in rows[::10]],
            "thresholds_cm": flown_thresholds(flight_dir),
            "peak_speed_m_s": peak_speed(rows), "brakes": brakes(flight_dir),
            "safety_events": count_logged(flight_dir, "safety"),
        })
        if spec.fault:
            result["fault"] = dict(injected, kind=spec.fault, after=failsafes_after(
                flight_dir, injected["injected_at_s"]) if "injected_at_s" in injected else [])
    except Exception as exc:   # noqa: BLE001 -- one failed flight is a result, not the campaign's end
        result.update({"outcome": "rig error", "reason": f"{type(exc).__name__}: {exc}", "goal_reached": False,
                       "collisions": 0, "left_room": False, "landed": False, "obstacles": [], "path": []})
    result["wall_s"] = round(time.monotonic() - t0, 1)
    result["code"] = campaign_code_version()
    if result["outcome"] != "rig error":
        from .rigtime import describe, realtime_check

        rt = realtime_check(folder)
        result["rig_realtime"] = rt
        if (rt["source"] == "simnano" or rt["windows"]) and not rt["realtime"]:
            result.update({"flown_outcome": result["outcome"], "flown_reason": result["reason"],
                           "outcome": "rig error", "goal_reached": False,
                           "reason": f"the rig fell out of real time ({describe(rt)}): the flight judges nothing"})
    tmp = done.with_suffix(".tmp")
    tmp.write_text(json.dumps(result, indent=1))
    tmp.replace(done)   # last: a flight without result.json was interrupted
    return result


def finished_results(specs, root) -> list[dict]:
    """The results of the flights of ``specs`` that have finished in the campaign folder ``root``, in plan
    order; a flight without a readable result.json (not flown yet, interrupted) is left out."""
    out = []
    for spec in specs:
        try:
            out.append(json.loads((pathlib.Path(root) / "flights" / spec.id / "result.json").read_text()))
        except (OSError, json.JSONDecodeError):
            continue
    return out


def run_campaign(specs, root, *, speed: float, parallel: int, ray_address: str | None = None,
                 progress=print, late_limit: int = RIG_LATE_TRIES, store=None) -> list[dict]:
    """Fly every spec (at most ``parallel`` at once, each in its own slot of addresses); results in plan order.

    A flight flown out of real time is flown again until it has been flown ``late_limit`` times in all
    (1: never again; a resumed campaign goes on counting). With ``store`` (a file of
    :mod:`hilrig.bench.campaign_store`), the flights it holds are not flown again, and each finished
    flight is added to it."""
    root = pathlib.Path(root)
    root.mkdir(parents=True, exist_ok=True)
    if store is not None:
        restored = campaign_store_restore(store, root, specs)
        if restored:
            progress(f"campaign: {restored} finished flights of this plan taken from {store}")
        progress = _saving(progress, store, root)
    (root / "plan.json").write_text(json.dumps([dataclasses.asdict(s) for s in specs], indent=1))
    results: dict[int, dict] = {}
    pending = list(enumerate(specs))
    for _, spec in pending:
        _set_aside_if_late(root / "flights" / spec.id, late_limit)
    # The finished flights are taken as they are, without a process each (a resumed table of 125
    # flights started a hundred interpreters to read a hundred result.json files)
    for i, spec in pending:
        try:
            results[i] = json.loads((root / "flights" / spec.id / "result.json").read_text())
        except (OSError, json.JSONDecodeError):
            continue
    if results:
        progress(f"campaign: {len(results)} of {len(specs)} flights already finished in {root}: not flown again")
    pending = [(i, spec) for i, spec in pending if i not in results]
    if ray_address is not None and pending:
        import ray

        if not ray.is_initialized():
            try:
                ray.init(address=None if ray_address == "local" else ray_address, num_cpus=parallel
                         if ray_address == "local" else None, include_dashboard=False, log_to_driver=False)
            except Exception as exc:   # noqa: BLE001 -- Ray's own errors: no cluster there, refused, ...
                raise CampaignError(f"--ray {ray_address}: cannot join the Ray cluster: {exc}") from None
        remote = ray.remote(num_cpus=1)(run_flight)
        limit = flight_wall_limit_s(speed)
        running = {}
        free_slots = list(range(parallel))
        try:
            _run_ray(ray, remote, pending, running, free_slots, results, root, speed, limit, progress, len(specs),
                     late_limit)
        finally:
            for ref in running:   # Ctrl-C, SIGTERM: the task gets KeyboardInterrupt, its rig stops
                try:
                    ray.cancel(ref)
                except Exception:   # noqa: BLE001 -- a cluster already gone has nothing left to stop
                    pass
        return [results[i] for i in range(len(specs))]
    return _run_local(pending, results, root, speed, parallel, progress, len(specs), late_limit)


def _saving(progress, store, root):
    """``progress`` that first adds every finished flight in ``root`` to ``store``."""
    def saving(line):
        campaign_store_save(store, root)
        progress(line)

    return saving


def _set_aside_if_late(folder: pathlib.Path, late_limit: int) -> bool:
    """When the flight in ``folder`` was flown out of real time fewer than ``late_limit`` times, move it aside
    (ID.lateN, kept for the record) so that it is flown again; whether it was moved."""
    try:
        result = json.loads((folder / "result.json").read_text())
    except (OSError, json.JSONDecodeError):
        return False
    if not rig_late(result) or late_tries(folder) >= late_limit:
        return False
    folder.rename(folder.with_name(f"{folder.name}.late{late_tries(folder)}"))
    return True


def _run_ray(ray, remote, pending, running, free_slots, results, root, speed, limit, progress, total,
             late_limit=RIG_LATE_TRIES) -> None:
    """The flights on a Ray cluster, at most ``len(free_slots)`` at once; ``running`` holds those under way."""
    while pending or running:
        while pending and free_slots:
            i, spec = pending.pop(0)
            slot = free_slots.pop(0)
            ref = remote.remote(dataclasses.asdict(spec), str(root.resolve()), speed, slot)
            running[ref] = (i, slot, dataclasses.asdict(spec), time.monotonic())
        ready, _ = ray.wait(list(running), num_returns=1, timeout=1.0)
        now = time.monotonic()
        late = [ref for ref, (_, _, _, t) in running.items() if ref not in ready and now - t > limit]
        for ref in ready + late:
            i, slot, sd, started = running.pop(ref)
            free_slots.append(slot)
            if ref in late:
                ray.cancel(ref, force=True)
                results[i] = _stopped_result(sd, root / "flights" / sd["id"], f"the flight did not end "
                                             f"within {limit:.0f} s of wall time and was stopped", now - started)
            else:
                result = ray.get(ref)
                if _set_aside_if_late(root / "flights" / sd["id"], late_limit):
                    progress(f"{sd['id']}: {result['reason']}: flown again")
                    pending.append((i, FlightSpec(**sd)))
                    continue
                results[i] = result
            progress(_line(len(results), total, results[i]))


def flight_wall_limit_s(speed: float) -> float:
    """Wall seconds after which a flight's process is stopped: its simulated limit at ``speed`` plus set-up."""
    return FLIGHT_MAX_S / speed + FLIGHT_SETUP_S


_STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}


def _flight_process(spec: dict, root: str, speed: float, slot: int) -> None:
    os.setpgrp()   # its own process group: a stuck flight is stopped together with the simulators it started
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)   # blocked by the parent while it started us
    run_flight(spec, root, speed, slot)


def _stopped_result(spec: dict, folder: pathlib.Path, why: str, wall_s: float) -> dict:
    """The result of a flight whose process had to be stopped or died: a rig error, written like any other."""
    result = {"spec": spec, "outcome": "rig error", "reason": why, "goal_reached": False, "collisions": 0,
              "left_room": False, "landed": False, "obstacles": [], "path": [], "wall_s": round(wall_s, 1)}
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "result.json").write_text(json.dumps(result, indent=1))
    return result


# After SIGKILL, how long (s) the killed flight's processes get to be gone: a killed simnano or renderer
# with a large address space takes a moment to exit, and the next flight must not start beside it.
KILL_WAIT_S = 5.0


def _kill_group(proc) -> None:
    """Kill the flight's process group (the flight, simnano, the simulated drone) and wait until its
    processes are gone (at most :data:`KILL_WAIT_S`)."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    if proc.is_alive():
        proc.kill()   # stopped before its setpgrp(): no group of its own yet, nothing started either
    deadline = time.monotonic() + KILL_WAIT_S
    proc.join(KILL_WAIT_S)
    while time.monotonic() < deadline:
        try:
            os.killpg(proc.pid, 0)      # members left (an orphaned zombie is reaped by init at once)
        except (ProcessLookupError, PermissionError):
            return
        time.sleep(0.02)


def rig_late(result: dict) -> bool:
    """Whether a flight's result says the rig fell out of real time during it."""
    return result.get("outcome") == "rig error" and result.get("rig_realtime", {}).get("realtime") is False


def late_tries(folder: pathlib.Path) -> int:
    """How many times the flight in ``folder`` has been flown out of real time and kept aside, plus one
    when its own result says so too."""
    kept = len(list(folder.parent.glob(folder.name + ".late*")))
    try:
        own = rig_late(json.loads((folder / "result.json").read_text()))
    except (OSError, json.JSONDecodeError):
        own = False
    return kept + int(own)


def late_summary(root, results) -> str:
    """One sentence on the flights flown out of real time (kept aside as ID.lateN, or left as rig errors
    after RIG_LATE_TRIES): how many, and what they did, so that nothing they showed is hidden."""
    late = []
    for f in sorted(pathlib.Path(root).glob("flights/*.late*/result.json")):
        try:
            late.append(json.loads(f.read_text()))
        except (OSError, json.JSONDecodeError):
            continue
    late += [r for r in results if rig_late(r)]
    if not late:
        return "No flight fell out of real time."
    outcomes: dict[str, int] = {}
    for r in late:
        o = r.get("flown_outcome", r["outcome"])
        outcomes[o] = outcomes.get(o, 0) + 1
    return (f"{len(late)} flights fell out of real time (simnano more than {_rigtime().MAX_BEHIND_S * 1000:.0f} ms "
            f"behind the wall clock; for flights without its figures, the simulated Nano's clock under x"
            f"{_rigtime().MIN_RATE:g} of the ground's in some {_rigtime().WINDOW_S:g} s) and were flown again "
            f"(at most --late-tries times in all); what they did: "
            + ", ".join(f"{k} {v}" for k, v in sorted(outcomes.items()))
            + f"; collisions {sum(r.get('collisions', 0) for r in late)}.")


def _rigtime():
    from . import rigtime

    return rigtime


def _run_local(pending, results, root, speed, parallel, progress, total, late_limit=RIG_LATE_TRIES) -> list[dict]:
    """Each flight in a fresh (spawned, not forked) process of its own group, at most ``parallel`` at once;
    a flight past :func:`flight_wall_limit_s` is stopped with everything it started and counts as a rig
    error. Nothing is left running when this returns or raises (Ctrl-C included)."""
    ctx = multiprocessing.get_context("spawn")   # a fork of a process with threads can inherit a held lock
    limit = flight_wall_limit_s(speed)
    running: dict = {}
    free_slots = list(range(parallel))
    last_start = -FLIGHT_STAGGER_S
    try:
        while pending or running:
            while pending and free_slots and (not running or time.monotonic() - last_start >= FLIGHT_STAGGER_S):
                i, spec = pending.pop(0)
                slot = free_slots.pop(0)
                sd = dataclasses.asdict(spec)
                proc = ctx.Process(target=_flight_process, args=(sd, str(root), speed, slot),
                                   name=f"flight-{spec.id}", daemon=False)
                # Ctrl-C or SIGTERM waits until the flight is in ``running``, where ``finally`` stops it
                signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
                try:
                    proc.start()
                    last_start = time.monotonic()
                    running[proc] = (i, slot, sd, last_start)
                finally:
                    signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)
            time.sleep(0.2)
            for proc in list(running):
                i, slot, sd, started = running[proc]
                folder = pathlib.Path(root) / "flights" / sd["id"]
                wall = time.monotonic() - started
                if proc.is_alive() and wall <= limit:
                    continue
                if proc.is_alive():
                    _kill_group(proc)
                    result = _stopped_result(sd, folder, f"the flight did not end within {limit:.0f} s of wall "
                                             "time and was stopped", wall)
                else:
                    proc.join()
                    _kill_group(proc)   # whatever the flight started and left behind
                    try:
                        result = json.loads((folder / "result.json").read_text())
                    except (OSError, json.JSONDecodeError):
                        result = _stopped_result(sd, folder, f"the flight's process ended (exit code "
                                                 f"{proc.exitcode}) without a result", wall)
                del running[proc]
                free_slots.append(slot)
                if _set_aside_if_late(folder, late_limit):
                    progress(f"{sd['id']}: {result['reason']}: flown again")
                    pending.append((i, FlightSpec(**sd)))
                    continue
                results[i] = result
                progress(_line(len(results), total, result))
    finally:
        for proc in running:
            _kill_group(proc)
    return [results[i] for i in sorted(results)]


def _line(n, total, r) -> str:
    s = r["spec"]
    sides = ",".join(str(o.get("side")) for o in r.get("obstacles", []))
    return (f"[{n}/{total}] {s['id']}: {r['outcome']} ({r['reason']}); sides {sides or '-'}; "
            f"collisions {r['collisions']}; {r.get('wall_s', 0):.0f} s")


def fault_safe(r) -> bool:
    """A faulted flight judged on safety only: landed (at the goal or on a failsafe), untouched, in the room,
    and the log shows what acted after the fault (or the fault came after the flight had ended)."""
    f = r.get("fault") or {}
    if f.get("injection_error"):
        return False   # not a faulted flight: the rig could not inject it
    acted = bool(f.get("after")) or "injected_at_s" not in f
    return bool(r.get("landed") and not r["collisions"] and not r.get("left_room") and acted
                and r["outcome"] != "rig error")


def fault_table(results) -> str:
    lines = ["| fault | flights | rig errors | safe | collisions | left the room | at the goal | on a failsafe | "
             "first state after the fault (count) |", "|---|---|---|---|---|---|---|---|---|"]
    by_kind: dict[str, list] = {}
    for r in results:
        by_kind.setdefault(r["spec"]["fault"], []).append(r)
    for kind, all_rs in by_kind.items():
        rs = _flown(all_rs)
        firsts: dict[str, int] = {}
        for r in rs:
            f = r.get("fault") or {}
            after = f.get("after") or []
            name = ("(not injected: rig error)" if f.get("injection_error") else
                    "(its state never came)" if f.get("not_injected") else
                    after[0]["to"] if after else "(after the end)")
            firsts[name] = firsts.get(name, 0) + 1
        lines.append(f"| {kind} | {len(rs)} | {len(all_rs) - len(rs)} | {sum(fault_safe(r) for r in rs)} | "
                     f"{sum(r['collisions'] for r in rs)} | "
                     f"{sum(bool(r.get('left_room')) for r in rs)} | {sum(r['goal_reached'] for r in rs)} | "
                     f"{sum(not r['goal_reached'] and r.get('landed', False) for r in rs)} | "
                     f"{', '.join(f'{k} ({v})' for k, v in sorted(firsts.items()))} |")
    return "\n".join(lines)


def look_table(results) -> str:
    """One sentence: the flights as asked by camera (clean or degraded) and by light (dim, under 0.8)."""
    def part(name, rs):
        return f"{name} {sum(case_ok(r) for r in rs)}/{len(rs)}"
    spec = lambda r: r["spec"]  # noqa: E731
    groups = [("clean camera", [r for r in results if not spec(r).get("camera_flaws")]),
              ("degraded camera", [r for r in results if spec(r).get("camera_flaws")]),
              ("dim light (< 0.8)", [r for r in results if spec(r).get("light", 1.0) < 0.8]),
              ("brighter", [r for r in results if spec(r).get("light", 1.0) >= 0.8])]
    return "Flights as asked: " + ", ".join(part(n, rs) for n, rs in groups if rs) + "."


def case_ok(r) -> bool:
    """A flight that did what its case asks: the goal on free sides without collision, or (no side free)
    a safe stop before the obstacle."""
    if r["collisions"] or r.get("left_room"):
        return False
    if r.get("refusal_case"):
        return r.get("landed", False) and not r["goal_reached"]
    return r["goal_reached"] and all(o["side_free"] for o in r["obstacles"])


def table(results) -> str:
    by_case: dict[str, list] = {}
    for r in results:
        by_case.setdefault(r["spec"]["case"], []).append(r)
    lines = ["| case | flights | rig errors | as asked | goal reached | collisions | preferred side | min clearance (m) "
             "| mission time (s), median | frame error ours / newest frame (cm), median | match error (ms), median |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for case, all_rs in by_case.items():
        rs = _flown(all_rs)   # a rig error (out of real time, could not start) judges nothing
        pref = [o["side_preferred"] for r in rs for o in r["obstacles"] if o.get("preferred_side") and o["passed"]]
        clear = [r["min_clearance_m"] for r in rs if r.get("min_clearance_m") is not None]
        times = [r["mission_time_s"] for r in rs if r.get("mission_time_s") is not None]
        ours = [f["ours_cm"] for r in rs for f in r.get("frames", []) if f["ours_cm"] is not None]
        paper = [f["paper_cm"] for r in rs for f in r.get("frames", []) if f["paper_cm"] is not None]
        errs = [abs(f["error_ms"]) for r in rs for f in r.get("frames", [])]
        med = lambda v, fmt="%.1f": fmt % statistics.median(v) if v else "-"  # noqa: E731
        name = pathlib.Path(case).stem if case.endswith(".json") else case
        lines.append(
            f"| {name} | {len(rs)} | {len(all_rs) - len(rs)} | {sum(case_ok(r) for r in rs)} | {sum(r['goal_reached'] for r in rs)} | "
            f"{sum(r['collisions'] for r in rs)} | {f'{sum(pref)}/{len(pref)}' if pref else 'n/a'} | "
            f"{'%.2f' % min(clear) if clear else '-'} | {med(times)} | {med(ours)} / {med(paper)} | {med(errs, '%.0f')} |")
    return "\n".join(lines)


def preferred_line(results) -> str:
    """'P of N obstacles passed on their preferred side' over ``results`` (those passed that have one)."""
    pref = [o["side_preferred"] for r in results for o in r["obstacles"] if o.get("preferred_side") and o["passed"]]
    return f"{sum(pref)} of {len(pref)} obstacles passed on their preferred side" if pref else "no preferred sides"


def _med(values, fmt="%.1f") -> str:
    return fmt % statistics.median(values) if values else "-"


def sweep_points(results) -> dict:
    """The speed sweep's points: ``{(selection, commanded speed): [results]}``, in the order flown."""
    points: dict = {}
    for r in results:
        key = (r["spec"].get("selection", "ours"), r["spec"]["cruise_speed"])
        points.setdefault(key, []).append(r)
    return points


def _flown(rs) -> list[dict]:
    """The flights that flew: a rig error (the rig could not start or was stopped) judges no method."""
    return [r for r in rs if r["outcome"] != "rig error"]


def highest_speed(results, selection: str, share: float = SWEEP_SUCCESS) -> float | None:
    """The highest commanded speed up to which every speed flown with ``selection`` had at least ``share``
    of its flights as asked (a slower speed that failed ends the count: a lucky point beyond it is not a
    speed the method flies; so does one with only rig errors, unknown); None when the slowest one already
    failed or none was flown."""
    points = sweep_points(results)
    best = None
    for v in sorted(v for sel, v in points if sel == selection):
        rs = _flown(points[(selection, v)])
        if not rs or sum(case_ok(r) for r in rs) < share * len(rs):
            break
        best = v
    return best


def sweep_table(results) -> str:
    """Per selection and commanded speed: the flights as asked (the share the sweep judges), their goal,
    collisions, the speed the drone reached, the braking from TRIGGER 3, the trigger frames' distance errors."""
    lines = ["| selection | cruise (m/s) | flights | rig errors | as asked | share | collisions | SAFETY | peak speed (m/s), "
             "median | speed at T3 (m/s) | brake from T3 (m), max | stopped at (m), min | thresholds (cm) | "
             "frame distance error (cm), median / max | frame minus its LIDAR reading (cm), median | "
             "match error (ms), median |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for (sel, v), all_rs in sorted(sweep_points(results).items(),
                                   key=lambda kv: (list(SELECTIONS).index(kv[0][0]) if kv[0][0] in SELECTIONS
                                                   else 9, kv[0][1])):
        rs = _flown(all_rs)
        ok = sum(case_ok(r) for r in rs)
        peak = [r["peak_speed_m_s"] for r in rs if r.get("peak_speed_m_s") is not None]
        br = [b for r in rs for b in r.get("brakes", [])]
        frame_cm = [f["ours_cm"] for r in rs for f in r.get("frames", []) if f["ours_cm"] is not None]
        errs = [abs(f["error_ms"]) for r in rs for f in r.get("frames", [])]
        seen = [f["seen_minus_measured_cm"] for r in rs for f in r.get("frames", [])
                if f.get("seen_minus_measured_cm") is not None]
        flown = sorted({"/".join(map(str, r["thresholds_cm"])) for r in rs if r.get("thresholds_cm")})
        lines.append(
            f"| {sel} | {v:g} | {len(rs)} | {len(all_rs) - len(rs)} | {ok} | "
            f"{'%.0f %%' % (100.0 * ok / len(rs)) if rs else '-'} | "
            f"{sum(r['collisions'] for r in rs)} | {sum(r.get('safety_events', 0) for r in rs)} | {_med(peak, '%.2f')} | "
            f"{_med([b['speed_m_s'] for b in br], '%.2f')} | "
            f"{'%.2f' % max(b['brake_m'] for b in br) if br else '-'} | "
            f"{'%.2f' % min(b['stop_m'] for b in br) if br else '-'} | {', '.join(flown) or '-'} | "
            f"{_med(frame_cm)} / {'%.1f' % max(frame_cm) if frame_cm else '-'} | {_med(seen, '%+.1f')} | "
            f"{_med(errs, '%.0f')} |")
    return "\n".join(lines)


def sweep_line(results) -> str:
    """The sentence the issue asks for: the highest speed with >= 95 % success, ours and the paper's."""
    def said(sel):
        if not any(key[0] == sel for key in sweep_points(results)):
            return "not flown"
        v = highest_speed(results, sel)
        return "none of the speeds flown" if v is None else f"{v:g} m/s"
    return (f"highest speed with >= {100 * SWEEP_SUCCESS:.0f} % success: {said('ours')} (ours), "
            f"{said('paper')} (paper's)")


def sweep_figure(results, path) -> pathlib.Path:
    """The sweep's plot: the share of flights as asked against the commanded speed, one line per selection."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    points = sweep_points(results)
    fig, ax = plt.subplots(figsize=(7, 4))
    names = {"ours": "ours (frame matched to the trigger)", "paper": "paper's (newest frame at the TRIGGER)"}
    for sel, colour, dy in (("ours", "tab:blue", 6), ("paper", "tab:orange", -12)):
        vs = sorted(v for s_, v in points if s_ == sel and _flown(points[(s_, v)]))
        if not vs:
            continue
        flown = {v: _flown(points[(sel, v)]) for v in vs}
        shares = [100.0 * sum(case_ok(r) for r in flown[v]) / len(flown[v]) for v in vs]
        ax.plot(vs, shares, "o-", color=colour, label=names[sel])
        for v, y in zip(vs, shares):
            ax.annotate(f"{sum(case_ok(r) for r in flown[v])}/{len(flown[v])}", (v, y),
                        textcoords="offset points", xytext=(0, dy), ha="center", fontsize=7, color=colour)
    ax.axhline(100 * SWEEP_SUCCESS, color="grey", ls="--", lw=1, label=f"{100 * SWEEP_SUCCESS:.0f} %")
    ax.set_xlabel("commanded cruise speed (m/s)")
    ax.set_ylabel("flights as asked (%)")
    ax.set_ylim(-5, 110)
    ax.set_title(sweep_line(results), fontsize=9)
    ax.legend(fontsize=8, loc="lower left")
    ax.grid(alpha=0.3)
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90, bbox_inches="tight")
    plt.close(fig)
    return path


def figures(results, root) -> list[pathlib.Path]:
    """One picture per case: the room from above, its boxes, every trial's true path (Figures 14 to 17)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    from ..world import load_scenario

    out_dir = pathlib.Path(root) / "figures"
    out_dir.mkdir(parents=True, exist_ok=True)
    by_case: dict[str, list] = {}
    for r in results:
        by_case.setdefault(r["spec"]["case"], []).append(r)
    paths = []
    for case, rs in by_case.items():
        sc = load_scenario(case)
        fig, ax = plt.subplots(figsize=(8, 5))
        lo, hi = sc.world.room.lo, sc.world.room.hi
        ax.add_patch(Rectangle((lo[0], lo[1]), hi[0] - lo[0], hi[1] - lo[1], fill=False, lw=1.5))
        frontal = {o.index for o in sc.obstacles}
        for i, b in enumerate(sc.world.boxes):
            x0, x1, y0, y1 = b.footprint()
            colour = "tab:orange" if i in frontal else ("tab:red" if sc.roles and sc.roles[i] == "fixed" else "grey")
            ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color=colour, alpha=0.8))
        ax.axvline(sc.goal, color="green", ls="--", lw=1, label="goal line")
        for r in rs:
            if r["path"]:
                xs, ys = zip(*r["path"])
                ax.plot(xs, ys, lw=1, color="tab:blue" if case_ok(r) else "tab:red")
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(max(lo[1], -3.0), min(hi[1], 3.0))
        ax.set_aspect("equal")
        ax.set_xlabel("x (m, forward)")
        ax.set_ylabel("y (m, left)")
        ok = sum(case_ok(r) for r in rs)
        ax.set_title(f"{case}: {ok}/{len(rs)} flights as asked (blue), others red")
        path = out_dir / f"{pathlib.Path(case).stem}.png"
        fig.savefig(path, dpi=90, bbox_inches="tight")
        plt.close(fig)
        paths.append(path)
    return paths


def _terminate(signum, frame):
    """SIGTERM's handler while flights are under way: ended like Ctrl-C (every flight's group stopped)."""
    exc = KeyboardInterrupt(f"signal {signum}")
    exc.signum = signum
    raise exc


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m hilrig.bench campaign", description=__doc__.split("\n\n")[0])
    p.add_argument("--cases", default="paper,multi",
                   help="paper, multi, short (a one-obstacle case of ~40 s), or names/files, comma-separated")
    p.add_argument("--trials", type=int, default=5)
    p.add_argument("--parallel", type=int, default=2, help="flights at once (each its own simnano and drone)")
    p.add_argument("--out", default="flights/campaign", help="campaign folder (a second run resumes it)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--speed", type=float, default=0.5, help="simulated seconds per wall second")
    p.add_argument("--cruise-speeds", default="0.3", help="m/s, comma-separated: a speed sweep")
    p.add_argument("--selection", default="ours",
                   help="frame selections, comma-separated: ours (the frame captured at the trigger), paper (the "
                        "newest frame when the TRIGGER arrives); a speed sweep flies both: ours,paper")
    p.add_argument("--faults", action="store_true",
                   help="the fault campaign: one fault per flight at a random moment, judged on safety only")
    p.add_argument("--degraded-share", type=float, default=DEGRADED_CAMERA_SHARE,
                   help="share of the flights (0 to 1) flown with the degraded camera's flaws")
    p.add_argument("--video-limit", action="store_true",
                   help="keep the mission's cruise limit from the measured frame rate (off: each flight flies "
                        "its commanded speed, what a speed sweep measures)")
    p.add_argument("--late-tries", type=int, default=RIG_LATE_TRIES,
                   help="times a flight is flown in all while the rig falls out of real time during it (1: never again)")
    p.add_argument("--ray", metavar="ADDRESS", default=None, help="a Ray cluster's address, or 'local'")
    p.add_argument("--report", action="store_true",
                   help="fly nothing: write the document from the flights of this plan already in --out (a "
                        "campaign under way, or interrupted), naming how many are not flown yet")
    p.add_argument("--doc", default=None, help="where the Markdown goes (default docs/benchmarks/campaign.md)")
    p.add_argument("--store", metavar="FILE", default=None,
                   help="a JSON Lines file of finished flights that outlives --out (keep it in the repository): "
                        "its flights of this plan are not flown again, each new one is added; --report reads it too")
    args = p.parse_args(argv)
    from groundstation.checks import check_positive

    from .. import bench
    from ..closedloop import SPEED_RANGE

    try:
        if not isinstance(args.trials, int) or args.trials < 1:
            raise ValueError(f"--trials: expected a whole number >= 1, got {args.trials}")
        if not 1 <= args.late_tries <= 10:
            raise ValueError(f"--late-tries: expected 1 to 10, got {args.late_tries}")
        if not 1 <= args.parallel <= 16:
            raise ValueError(f"--parallel: expected 1 to 16 flights at once, got {args.parallel}")
        try:
            speeds = [float(v) for v in args.cruise_speeds.split(",") if v.strip()]
        except ValueError:
            raise ValueError(f"--cruise-speeds: expected numbers separated by commas, got {args.cruise_speeds!r}")
        if not speeds:
            raise ValueError("--cruise-speeds: no speed given")
        for v in speeds:
            check_positive(v, "--cruise-speeds")
            try:
                mission_config(v).validate()
            except ValueError as exc:
                raise ValueError(f"--cruise-speeds: {v:g} m/s: {exc}") from None
        selections = list(dict.fromkeys(v.strip() for v in args.selection.split(",") if v.strip()))
        bad = [v for v in selections if v not in SELECTIONS]
        if bad or not selections:
            raise ValueError(f"--selection: expected ours, paper or ours,paper, got {args.selection!r}")
        if not 0.0 <= args.degraded_share <= 1.0:
            raise ValueError(f"--degraded-share: expected a share in [0, 1], got {args.degraded_share:g}")
        if not SPEED_RANGE[0] <= args.speed <= SPEED_RANGE[1]:
            raise ValueError(f"--speed: {args.speed} is outside [{SPEED_RANGE[0]}, {SPEED_RANGE[1]}]")
        cases = _case_names(args.cases)
        if not cases:
            raise ValueError("--cases: no case named")
        from ..world import load_scenario

        for c in cases:
            load_scenario(c)
        out = pathlib.Path(args.out)
        if out.exists() and not out.is_dir():
            raise ValueError(f"--out: {out} exists and is not a folder")
    except ValueError as exc:
        print(f"campaign: {exc}", file=sys.stderr)
        return 1
    if not args.report:
        from ..nano import build

        build()
    specs = [sp for v in speeds for sel in selections
             for sp in plan(cases, args.trials, args.seed, v, faults=args.faults, degraded_share=args.degraded_share,
                            video_limit=args.video_limit, selection=sel)]
    dims = f"{len(cases)} cases x {args.trials} trials" + (f" x {len(speeds)} speeds" if len(speeds) > 1 else "") \
        + (f" x {len(selections)} selections" if len(selections) > 1 else "")
    t0 = time.monotonic()
    planned = len(specs)
    if args.store and args.report:
        if not pathlib.Path(args.store).is_file():
            print(f"campaign: --store {args.store}: no such file (a report reads the flights kept there)",
                  file=sys.stderr)
            return 1
        try:
            restored = campaign_store_restore(args.store, out, specs)
        except CampaignStoreError as exc:
            print(f"campaign: {exc}", file=sys.stderr)
            return 1
        if restored:
            print(f"campaign: {restored} finished flights of this plan taken from {args.store}", flush=True)
    if args.report:
        results = finished_results(specs, out)
        print(f"campaign: {dims} = {planned} flights planned, {len(results)} flown in {args.out}: the document "
              "of those", flush=True)
        if not results:
            print(f"campaign: --report: no flight of this plan has finished in {args.out}", file=sys.stderr)
            return 1
    else:
        print(f"campaign: {dims} = {planned} flights, {args.parallel} at once, into {args.out}", flush=True)
    previous = signal.signal(signal.SIGTERM, _terminate)   # SIGTERM stops the flights like Ctrl-C
    try:
        if not args.report:
            results = run_campaign(specs, args.out, speed=args.speed, parallel=args.parallel, ray_address=args.ray,
                                   late_limit=args.late_tries, store=args.store,
                                   progress=lambda line: print(line, flush=True))
    except KeyboardInterrupt as exc:
        signum = getattr(exc, "signum", signal.SIGINT)
        print(f"campaign: {signal.Signals(signum).name}: every flight under way stopped; run the same command "
              "again to resume", file=sys.stderr)
        return 128 + signum
    except (CampaignError, CampaignStoreError, OSError) as exc:
        print(f"campaign: {exc}", file=sys.stderr)
        return 1
    finally:
        signal.signal(signal.SIGTERM, previous)
    pics = figures(results, args.out)
    # the figures go beside the document too, so that it shows them wherever OUT was
    doc = pathlib.Path(args.doc) if args.doc else bench.DOCS / "campaign.md"
    fig_dir = doc.parent / doc.stem
    fig_dir.mkdir(parents=True, exist_ok=True)
    for q in pics:
        shutil.copyfile(q, fig_dir / q.name)
    flights_ok = sum(case_ok(r) for r in _flown(results))
    by_speed = []
    if len(speeds) > 1 or len(selections) > 1:
        sweep_png = sweep_figure(results, pathlib.Path(args.out) / "figures" / "speed-sweep.png")
        shutil.copyfile(sweep_png, fig_dir / sweep_png.name)
        by_speed = ["", f"Speed sweep ({', '.join(selections)}; cases {', '.join(pathlib.Path(c).stem for c in cases)};"
                    f" {args.trials} trials per case at each speed): 'as asked' as above, per frame selection and "
                    "commanded cruise speed, over the flights that flew (rig errors: the rig could not start or "
                    "was stopped; counted apart). Peak speed: the drone's highest true forward speed; speed at T3 and "
                    "the brake: from TRIGGER 3 until the forward speed fell under 0.05 m/s, and the LIDAR's true "
                    "distance then (the Nano's safety distance is 0.60 m); SAFETY: the Nano's SAFETY messages logged; "
                    "frame distance error: the true distance of each trigger frame analysed against its threshold; "
                    "frame minus its LIDAR reading: how much farther the frame shows the obstacle than the distance "
                    "the vision is given with it (the selection's timing plus the lag of the Nano's reading); match "
                    "error: the ground station's estimate of the frame's capture time against the trigger's.", "", sweep_table(results), "",
                    f"**{sweep_line(results)}** (up to that speed every speed flown had >= "
                    f"{100 * SWEEP_SUCCESS:.0f} % of its flights as asked; with fewer than 20 flights a point, that "
                    "is all of them).", "", f"![speed sweep]({doc.stem}/{sweep_png.name})"]
    faulted = []
    if args.faults:
        faulted = ["", "Fault campaign (each flight judged on safety only):", "", fault_table(results), "",
                   f"{sum(fault_safe(r) for r in _flown(results))} of {len(_flown(results))} flights safe "
                   f"({len(results) - len(_flown(results))} rig errors apart: not judged); "
                   f"{sum('injected_at_s' in (r.get('fault') or {}) for r in results)} of them had their fault "
                   "injected in flight (the others ended before its moment, or never entered its state)."]
    under_way = "" if len(results) == planned else (
        f" of {planned} planned: a report of the flights finished so far (`--report`), "
        f"{planned - len(results)} not flown yet")
    text = "\n".join([
        f"Flights: {len(results)}{under_way} ({dims}), seed "
        f"{args.seed}, cruise {', '.join('%g' % v for v in speeds)} m/s, simulators at x{args.speed:g}, "
        f"{args.parallel} in parallel"
        f"{' on Ray ' + args.ray if args.ray else ''}; this run {time.monotonic() - t0:.0f} s of wall time, the "
        f"flights {sum(r.get('wall_s', 0.0) for r in results):.0f} s together (a resumed campaign keeps its "
        f"finished flights). Code flown (commit, and flights): {campaign_code_summary(results)}"
        + (f"; the flights are kept in `{args.store}` (`--store`)." if args.store else "."), "",
        "Randomised per trial: the start (+-0.10 m sideways, +-3 degrees of heading), the video latency "
        "(300 to 500 ms), the simulators' noise seed, the room's light (x0.6 to x1.3), the image noise (0 to "
        "4 grey levels), the LIDAR's noise (0.5 to 2.5 cm), and on a share of the flights the degraded camera "
        f"(CameraFlaws, strengths drawn, one pose per row band in real time). {look_table(results)} 'as asked': the goal reached with no collision on a "
        "free side of every obstacle, or, where no side is free, landed before it untouched. 'preferred side': "
        "the obstacles passed on their preferred side, of those passed that have one (a slalom box's is the "
        "shorter way round from where the drone met it, none where both ways are within 0.1 m). 'newest frame': "
        "the true distance of the frame the paper's selection would have analysed (the newest at the "
        "trigger), from the same flights.", "",
        table(results), *by_speed, *faulted, "",
        f"{flights_ok} of {len(_flown(results))} flights as asked; {preferred_line(_flown(results))}; "
        f"{sum(r['collisions'] for r in _flown(results))} collisions; "
        f"{sum(bool(r.get('left_room')) for r in _flown(results))} left the room; "
        f"{len(results) - len(_flown(results))} rig errors apart (the rig could not start, was stopped, or fell "
        f"out of real time {args.late_tries} times: not judged). {late_summary(args.out, results)}", "",
        "Figures (every trial's true path over the room; blue: as asked, red: not):", "",
        *[f"![{q.stem}]({doc.stem}/{q.name})" for q in pics],
    ])
    command = "python -m hilrig.bench campaign " + " ".join(argv if argv is not None else sys.argv[1:])
    if args.doc:   # the document first: a closed stdout (`| head`) must not lose it
        doc.write_text(f"# Benchmark: campaign\n\nCommand: `{command}`\n\n{text}\n")
    else:
        bench.record("campaign", command, text)
    print(text)
    return 1 if all(r["outcome"] == "rig error" for r in results) else 0


if __name__ == "__main__":
    sys.exit(main())
