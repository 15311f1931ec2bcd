"""The mission's settings in one place, each with its unit and why it has that value.

The cruise speed is bounded by the trigger spacing and the timing of the video: see
:func:`max_cruise_speed` and docs/flying.md.
"""

from __future__ import annotations

import dataclasses
import math

from ..checks import check_range

TRIGGER_SPACING_M = 0.15  # 150, 135, 120 cm (paper, section 3.1)
FRAME_SELECTIONS = ("matched", "newest")   # MissionConfig.frame_selection: ours, the paper's


def max_cruise_speed(*, spacing_m: float = TRIGGER_SPACING_M, frame_period_s: float = 1 / 15,
                     timing_uncertainty_s: float = 0.05, tolerance: float = 0.25) -> float:
    """Highest approach speed (m/s) at which each trigger frame is taken near its distance.

    A frame chosen for a trigger is captured up to half a frame period from the trigger's time (the
    frames are discrete) plus the uncertainty of the time conversions (the Nano's clock estimate,
    the video latency calibration, the LIDAR filter's lag). At speed ``v`` the frame is then up to
    ``v * (frame_period_s / 2 + timing_uncertainty_s)`` metres from the trigger distance; the
    vision's distance ratios assume 15 cm and 30 cm separations, so that error must stay a small
    ``tolerance`` of the spacing.

    With the defaults (15 fps as the simulated drone renders on a loaded machine, 50 ms of timing
    uncertainty, a quarter of the spacing): 0.45 m/s; at 30 fps: 0.56 m/s. The paper took the
    newest frame, so its timing error was the whole ~400 ms latency: 0.0375 / 0.433 = 0.09 m/s,
    which is why its drone had to fly so slowly.

    Parameters
    ----------
    spacing_m : float
        Distance between two trigger thresholds (metres).
    frame_period_s : float
        Time between two video frames (seconds).
    timing_uncertainty_s : float
        Uncertainty of a frame's capture time against the trigger's time (seconds).
    tolerance : float
        Largest acceptable position error, as a fraction of ``spacing_m``.
    """
    check_range(spacing_m, "spacing_m", 0.01, 10.0)
    check_range(frame_period_s, "frame_period_s", 0.001, 5.0)
    check_range(timing_uncertainty_s, "timing_uncertainty_s", 0.0, 5.0)
    check_range(tolerance, "tolerance", 0.01, 1.0)
    return tolerance * spacing_m / (frame_period_s / 2.0 + timing_uncertainty_s)


@dataclasses.dataclass(frozen=True)
class MissionConfig:
    """Settings of :class:`~groundstation.mission.machine.Mission`, each with its unit and why.

    The unit is in the name (``_m`` metres, ``_s`` seconds, ``_cm``, ``_pct``, ``_hz``), or m/s for a
    speed. The Nano's own settings (thresholds, hysteresis, safety distance, DISTANCE rate) are not
    here: the mission reads them from the Nano's CONFIG and derives its distances from them.
    """

    goal_m: float = 8.0                 # distance to fly along the start heading before landing
    # How far past the goal line the drone may come to a stop: the brake for the goal starts when the
    # stopping distance from the forward speed, less this, reaches the line (at 0.3 m/s on the line, as the
    # paper; at 2 m/s 1.6 m before it: braking on the line slid 0.75 m past it into the front wall).
    goal_overrun_m: float = 0.2
    cruise_speed: float = 0.30          # below max_cruise_speed() with a margin for gusts and load
    avoid_speed: float = 0.25           # sideways and past the obstacle: slower, the LIDAR only sees ahead
    backoff_speed: float = 0.20         # backwards, blind (the LIDAR looks ahead): slower still, on known-free path
    # Velocity control on navdata's vx/vy: tilt fraction = feed_forward * v + gain * (v - measured).
    # Full stick (12 degrees) settles near 2.1 m/s against the drone's drag, hence 1 / 2.1.
    feed_forward: float = 0.48
    gain: float = 0.6
    max_tilt: float = 0.35              # fraction of euler_angle_max; keeps the attitude (and the camera) calm

    takeoff_timeout_s: float = 12.0     # the AR.Drone 2.0 is airborne ~5 s after the command; twice that and more
    settle_s: float = 1.0               # hover after take-off before the cruise starts
    preflight_timeout_s: float = 10.0   # every preflight input comes at >= 1 Hz: 10 s is many chances, then refuse
    preflight_battery_pct: float = 30.0  # a flight of the 8 m course with retries takes ~2 min: a third of a pack
    battery_land_pct: float = 15.0      # the drone's own low-battery cut-in is ~10 %: land before it decides
    land_timeout_s: float = 10.0        # landing from 1 m takes ~3 s

    link_timeout_s: float = 1.5         # no HEALTH/DISTANCE for this long: link lost (DISTANCE is 10 Hz)
    navdata_timeout_s: float = 1.0      # navdata comes at 15 Hz
    video_stall_s: float = 1.0          # no new video frame for this long: the video is stalled
    video_recover_s: float = 5.0        # a stall this long ends the flight (land)
    failsafe_hover_s: float = 1.0       # hover before landing after a failsafe (let the drone settle)

    brake_speed: float = 0.05           # braked when |v| is under this
    brake_timeout_s: float = 3.0        # from 0.3 m/s the position hold stops in ~1 s; after 3 s go on anyway
    decide_timeout_s: float = 8.0       # frame 3 arrives ~0.4 s after its trigger; the vision takes < 2 s
    min_confidence: float = 0.35        # the vision's score; under it the decision is not trusted
    # No side from the camera (or one under min_confidence): slide toward the side the vision did not see
    # blocked (its probe side) with the LIDAR's beam on the obstacle, and pass only where the beam reads
    # the lane clear beyond where PASS ends; nothing found within max_sidestep_m: land. False: land at once.
    lidar_probe: bool = True

    lidar_offset_m: float = 0.15        # the LIDAR (and camera) ahead of the drone's centre
    hull_radius_m: float = 0.26         # AR.Drone 2.0 with the indoor hull: 0.52 x 0.45 m
    lateral_margin_m: float = 0.25      # beyond the hull, between it and the obstacle's edge
    # The lane found, SIDESTEP slides on by the hull's half-width and this, the beam on what stands in the
    # hull's outer half (the beam is a line: a pole there is never read from the lane), then PASS flies
    # back to the lane while going forward.
    lane_sweep_margin_m: float = 0.10
    # The beam reads the lane "clear" when what it hits lies beyond where PASS will end plus the hull and
    # the margin (states._in_the_lane); a reading in the lane deeper than the front passed so far by more
    # than half this is something standing behind it, to be passed too.
    clear_jump_m: float = 0.5
    max_sidestep_m: float = 2.5         # farther sideways than this: give up and land
    obstacle_depth_m: float = 0.8       # assumed depth of an obstacle to fly past (the LIDAR cannot see it)
    pass_stop_m: float = 0.9            # while passing, something this close ahead: stop, sidestep more
    backoff_m: float = 0.3              # after a SAFETY: back off this far before sidestepping more
    emergency_stop_m: float = 0.75      # in cruise, something this close without the triggers: stop
    # While braking for the decision and deciding, the obstacle of the triggers lies at TRIGGER 3's
    # measured distance minus the distance flown since. A reading (DISTANCE or SAFETY) nearer than that
    # by more than this is something else in the beam (a person, a hand, a second obstacle sliding in):
    # the stop's range, and so the sidestep's and the pass's geometry, would be wrong, and the decision
    # was taken on a scene without it: no avoidance on it, back off and approach again (or land).
    # 0.15 m: the sensor's +-2.5 cm, the odometry's drift over the ~2 s of a brake and a decision, and
    # the beam's tilt while the drone pitches up to brake (which lengthens the range, never shortens it).
    stop_range_tolerance_m: float = 0.15
    safety_limit: int = 4               # SAFETY episodes in one manoeuvre before giving up (land)
    rearm_attempts: int = 2             # SET_MODE ACTIVE commands (each with the link's 3 tries) before landing

    # The vision's distance ratios assume frames 15 cm apart (30 cm for frames 1 and 3). A TRIGGER
    # sent late (the LIDAR blind while passing a threshold) carries the distance measured when it was
    # sent: the frames are then not 15 cm apart and the ratios mean nothing. Each pair of consecutive
    # TRIGGERs must be spacing_min_m..spacing_max_m apart by their measured_cm, or no decision is taken.
    spacing_min_m: float = 0.10
    spacing_max_m: float = 0.20
    missed_trigger_margin_cm: int = 10  # in cruise, under the Nano's last threshold minus this with < 3 TRIGGERs: brake
    approach_retries: int = 1           # a broken approach: back off and approach again this many times, then land
    retry_backoff_max_m: float = 1.0    # ...but no farther than this (backwards along the path just flown)
    lidar_timeout_s: float = 0.5        # no valid DISTANCE for this long (they come at 10 Hz): the LIDAR is blind
    lidar_recover_s: float = 3.0        # a blind LIDAR this long ends the flight (land)
    # After an avoidance, fly back to the take-off line (RETURN_TO_LINE: sideways, not forward, so that
    # the next obstacle enters the LIDAR's beam before the drone moves toward it).
    return_to_line: bool = True
    return_speed: float = 0.20          # sideways, m/s: the beam sweeps across what lies ahead of the line

    # The camera's cruise watch (groundstation.vision.watch). The LIDAR's beam is a few centimetres wide,
    # the hull 52 cm: an obstacle whose edge is in the hull's width beside the beam sends no TRIGGER
    # (a slalom's third box, the take-off heading 2 degrees off, was clipped so). While cruising, the
    # camera's expansion gives the depth of what lies ahead: points nearer than threshold 1, at the
    # drone's height, within hull_radius_m + watch_margin_m of the beam, seen watch_confirmations frames
    # in a row (one frame each watch_step_m flown): stop, and slide away from them until
    # their inner edge is hull_radius_m + lateral_margin_m beside the beam; on both sides of it: land.
    camera_watch: bool = True
    watch_step_m: float = 0.15          # the triggers' spacing: depth from frames 15 and 30 cm apart
    watch_margin_m: float = 0.10
    watch_confirmations: int = 2
    # Only what is clearly nearer than the LIDAR's reading: the points of the obstacle in the beam are the
    # triggers' (the expansion's depth of a face 1.2 to 1.6 m away came out 5 to 25 % near in the rig).
    watch_lidar_factor: float = 1.4
    # Only at a steady speed: within this fraction of the cruise speed. The odometry lags the drone by
    # ~0.2 s, so while it accelerates from a stop the step it reports between two frames is shorter than
    # the one flown, and every depth comes out near: at 1.5 m/s a wall 2.2 m ahead was seen at 1.3 m.
    watch_steady_fraction: float = 0.10

    # --- what the mission derives from the Nano's CONFIG (the Nano's configuration is the truth) ---
    # Preflight: the LIDAR must read beyond threshold 1 + hysteresis (where the Nano arms threshold 1)
    # plus this margin, cm: 7 cm is the sensor's noise (+-2.5 cm) and the filter's lag at take-off;
    # with the factory 150 cm and 3 cm: 160 cm.
    preflight_margin_cm: int = 7
    # A broken approach backs off until the LIDAR reads threshold 1 + hysteresis plus this, cm, so
    # that the Nano's trend estimate is surely above the arming level when SET_MODE ACTIVE re-arms
    # it: 12 cm is the noise plus the estimate's lag at the back-off speed; factory values: 165 cm.
    retry_margin_cm: int = 12
    # The configured spacing of consecutive thresholds, cm. The vision's distance ratios and the
    # template's references are for 15 cm (and 30 cm) between the frames; the measured gap is
    # judged against spacing_min_m..spacing_max_m (10..20 cm), and each TRIGGER's measured distance
    # jitters by the sensor's +-2.5 cm, so the configured spacing keeps that much inside: 13..17 cm.
    threshold_spacing_min_cm: int = 13
    threshold_spacing_max_cm: int = 17
    # DISTANCE reports per second, at least: the blind-LIDAR failsafe (lidar_timeout_s, 0.5 s) must
    # see two reports in its window with one lost, and at the cruise speed 5 Hz is 6 cm between two
    # readings of the stops that rely on DISTANCE (emergency_stop_m, pass_stop_m, the back-off).
    min_distance_rate_hz: int = 5
    # How long to wait for the Nano's CONFIG after GET_CONFIG before asking again (seconds): the
    # ACK comes in ~30 ms over the XBee, the command's retries take ~1.5 s.
    config_request_s: float = 2.0
    # The trigger distances follow the cruise speed (the paper flew 0.1 m/s with 150/135/120 cm): braking
    # from TRIGGER 3 must end before the Nano's safety distance. Braking from v takes
    # v * brake_reaction_s + v**2 / (2 * brake_decel_m_s2): the reaction is TRIGGER 3 over the XBee
    # (~30 ms), the next control tick (40 ms), the AT command (30 ms) and the drone tilting back
    # (~0.12 s); the AR.Drone 2.0's hover brake tilts up to its 12 degrees (g tan 12 = 2.1 m/s**2), 1.5
    # on average with the attitude's lag. T3 must leave that, plus brake_margin_cm, before safety_cm.
    brake_reaction_s: float = 0.25
    brake_decel_m_s2: float = 1.5
    brake_margin_cm: int = 10
    # The nearest TRIGGER 3 the mission asks for, cm: the paper's 120 cm, for which the vision's
    # references (and its expansion ratios, larger the nearer) were made; a faster cruise asks for more.
    trigger3_min_cm: int = 120
    # At preflight, set the Nano's thresholds (SET_CONFIG, persisted by the Nano) to T3 = the larger of
    # trigger3_min_cm and what braking at cruise_speed needs, T2 = T3 + 15, T1 = T3 + 30 (the paper's
    # spacing), when the Nano's differ. Off: the Nano's thresholds are flown as they are, or refused.
    thresholds_follow_speed: bool = True
    # The cruise speed is limited by the video: at the frame rate measured on the ground and during the
    # take-off, a trigger's frame must be taken near its distance (max_cruise_speed()). On: the cruise
    # flies at most that speed (logged); off: at cruise_speed whatever the video (a speed sweep that
    # measures beyond the limit).
    cruise_limit_from_video: bool = True
    # Which video frame each TRIGGER analyses. "matched": the frame captured nearest the trigger's
    # time (groundstation.drone.framesync: the Nano's clock, the drone's, the measured latency).
    # "newest": the newest frame decoded when the TRIGGER arrives on the laptop, what the paper did:
    # ~400 ms older than the trigger, so the frames show the scene farther away than their LIDAR
    # distance says; kept to fly the paper's method beside ours (the campaign's --selection paper).
    frame_selection: str = "matched"
    # With "newest" the frame is as old as the video's latency, not within a frame of the trigger: the
    # cruise limit from the video (cruise_limit_from_video) then takes this much timing uncertainty,
    # seconds: the AR.Drone 2.0's ~400 ms, which gives the paper's ~0.09 m/s.
    newest_frame_age_s: float = 0.4
    # Only to replay logs written before the ground station read the Nano's CONFIG: assume the
    # firmware's factory configuration. Never set for a flight (the preflight would trust a guess).
    assume_factory_nano_config: bool = False

    # --- other numbers of the states ---
    # Assumed distance to the obstacle when the LIDAR gave none at the stop (metres): the third
    # threshold (1.2 m), where the approach stopped.
    default_obstacle_m: float = 1.2
    rearm_timeout_s: float = 5.0        # no answer to SET_MODE ACTIVE for this long (3 tries of ~1.5 s): land
    # While backing off after a SAFETY: one is repeated every 100 ms while something is under the
    # safety distance, so none for this long means it has cleared (seconds).
    safety_clear_s: float = 0.5
    backoff_limit_factor: float = 3.0   # still SAFETY after backoff_m times this: something follows, land
    line_tolerance_m: float = 0.05      # off the take-off line by less than this: on it (navdata drift)
    # Operator HOVER: hold position for at most this long without a further command, then land
    # (seconds): the battery lasts ~10 min, and an unattended hover drifts.
    operator_hover_timeout_s: float = 30.0

    def validate(self) -> "MissionConfig":
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and (not math.isfinite(v) or v < 0):
                raise ValueError(f"{f.name}: {v!r} must be a finite number >= 0")
        check_range(self.goal_m, "goal_m", 0.5, 1000.0)
        check_range(self.goal_overrun_m, "goal_overrun_m", 0.0, 2.0)
        # the AR.Drone 2.0 settles near 2.1 m/s at full stick: a faster cruise cannot be flown (the limit
        # that matters in flight is the video's, cruise_limit_from_video, measured, not fixed here)
        check_range(self.cruise_speed, "cruise_speed", 0.05, 2.0)
        check_range(self.avoid_speed, "avoid_speed", 0.05, 1.0)
        check_range(self.max_tilt, "max_tilt", 0.05, 1.0)
        if self.feed_forward * self.cruise_speed > self.max_tilt:
            raise ValueError(f"cruise_speed: {self.cruise_speed:g} m/s needs max_tilt {self.feed_forward * self.cruise_speed:.2f} "
                             f"or more (its feed-forward alone), max_tilt is {self.max_tilt:g}")
        check_range(self.min_confidence, "min_confidence", 0.0, 1.0)
        check_range(self.threshold_spacing_min_cm, "threshold_spacing_min_cm", 1, self.threshold_spacing_max_cm)
        check_range(self.min_distance_rate_hz, "min_distance_rate_hz", 1, 50)
        check_range(self.brake_decel_m_s2, "brake_decel_m_s2", 0.1, 20.0)
        check_range(self.trigger3_min_cm, "trigger3_min_cm", 20, 3000)
        check_range(self.watch_confirmations, "watch_confirmations", 1, 10)
        check_range(self.watch_lidar_factor, "watch_lidar_factor", 1.0, 5.0)
        check_range(self.watch_margin_m, "watch_margin_m", 0.0, 1.0)
        check_range(self.lane_sweep_margin_m, "lane_sweep_margin_m", 0.0, 1.0)
        check_range(self.watch_step_m, "watch_step_m", 0.08, 1.0)   # vision.watch needs 15 cm over three frames
        check_range(self.watch_steady_fraction, "watch_steady_fraction", 0.01, 1.0)
        if self.frame_selection not in FRAME_SELECTIONS:
            raise ValueError(f"frame_selection: {self.frame_selection!r} is not one of "
                             f"{', '.join(FRAME_SELECTIONS)}")
        return self

    def as_dict(self) -> dict:
        """Every setting by name (written into the flight log's header)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "MissionConfig":
        """The settings logged by :meth:`as_dict`; names of older or newer versions are ignored."""
        if not isinstance(data, dict):
            raise ValueError(f"config: expected an object of settings, got {type(data).__name__}")
        kw = {}
        for f in dataclasses.fields(cls):
            if f.name not in data:
                continue
            v, kind = data[f.name], type(f.default)
            number = isinstance(v, (int, float)) and not isinstance(v, bool)
            if kind is bool and not isinstance(v, bool) or kind is int and not (number and float(v).is_integer()) \
                    or kind is float and not number or kind is str and not isinstance(v, str):
                raise ValueError(f"{f.name}: {v!r} is not a {kind.__name__}")
            kw[f.name] = v
        return cls(**kw).validate()


# --- the Nano's configuration ------------------------------------------------------------------
NANO_FIELDS = ("threshold1_cm", "threshold2_cm", "threshold3_cm", "hysteresis_cm", "safety_cm",
               "distance_rate_hz")
# The firmware's factory configuration (firmware/arduino_nano/src/defaults.h), only for
# MissionConfig.assume_factory_nano_config.
FACTORY_NANO_CONFIG = {"threshold1_cm": 150, "threshold2_cm": 135, "threshold3_cm": 120, "hysteresis_cm": 3,
                       "safety_cm": 60, "distance_rate_hz": 10}


def nano_fields(nano) -> dict:
    """The configuration fields of a CONFIG/SET_CONFIG message, or of a mapping (any subset of them)."""
    if isinstance(nano, dict):
        return {k: int(v) for k, v in nano.items() if k in NANO_FIELDS and v is not None}
    return {k: int(getattr(nano, k)) for k in NANO_FIELDS if hasattr(nano, k)}


def check_nano_config(cfg: MissionConfig, nano) -> list[str]:
    """What makes the Nano's configuration unusable for the mission; empty when it can fly.

    Parameters
    ----------
    cfg : MissionConfig
        The accepted ranges (``threshold_spacing_min_cm`` .. ``_max_cm``, ``min_distance_rate_hz``).
    nano : Config, SetConfig or dict
        The Nano's configuration. A mapping may hold only some fields (the options of
        ``groundstation config``): only the rules whose fields are all given are checked.

    Returns
    -------
    list of str
        One line per problem, each naming the setting (as ``groundstation config`` spells it).
    """
    f = nano_fields(nano)
    problems = []
    t = [f.get(f"threshold{i}_cm") for i in (1, 2, 3)]
    lo, hi = cfg.threshold_spacing_min_cm, cfg.threshold_spacing_max_cm
    gaps = [f"T{i + 1}-T{i + 2} is {t[i] - t[i + 1]} cm" for i in (0, 1)
            if t[i] is not None and t[i + 1] is not None and not lo <= t[i] - t[i + 1] <= hi]
    if gaps:
        shown = " ".join("?" if v is None else str(v) for v in t)
        problems.append(f"thresholds {shown} cm: {' and '.join(gaps)} apart, the vision's distance ratios need "
                        f"{lo} to {hi} cm (they assume 15 cm)")
    rate = f.get("distance_rate_hz")
    if rate is not None and rate < cfg.min_distance_rate_hz:
        problems.append(f"rate {rate} Hz: DISTANCE under {cfg.min_distance_rate_hz} Hz is too rare for the "
                        "blind-LIDAR failsafe and the stops that rely on it")
    safety = f.get("safety_cm")
    if safety is not None and t[2] is not None and safety >= t[2]:
        problems.append(f"safety {safety} cm: not under the last threshold T3 {t[2]} cm, the Nano would send "
                        "SAFETY before the third frame")
    elif safety is not None and t[2] is not None and t[2] < threshold3_needed_cm(cfg, safety):
        problems.append(f"thresholds: T3 {t[2]} cm is too near for braking at {cfg.cruise_speed:g} m/s: it takes "
                        f"{math.ceil(100 * stopping_distance_m(cfg) - 1e-9)} cm, so T3 must be at least "
                        f"{threshold3_needed_cm(cfg, safety)} cm (safety {safety} cm + the brake + "
                        f"{cfg.brake_margin_cm} cm)")
    return problems


def stopping_distance_m(cfg: MissionConfig, speed: float | None = None) -> float:
    """Distance (m) flown from TRIGGER 3 until the drone stops from ``speed`` (the cruise speed by default).

    ``speed * brake_reaction_s + speed**2 / (2 * brake_decel_m_s2)``: 0.11 m at 0.3 m/s, 0.58 m at
    1.0 m/s, 1.13 m at 1.5 m/s, 1.83 m at 2.0 m/s with the defaults.
    """
    v = cfg.cruise_speed if speed is None else speed
    return v * cfg.brake_reaction_s + v * v / (2.0 * cfg.brake_decel_m_s2)


def threshold3_needed_cm(cfg: MissionConfig, safety_cm: int) -> int:
    """The nearest TRIGGER 3 (cm) from which braking at the cruise speed ends before ``safety_cm``."""
    return int(safety_cm + math.ceil(100.0 * stopping_distance_m(cfg) - 1e-9) + cfg.brake_margin_cm)


def thresholds_for_speed(cfg: MissionConfig, nano) -> dict:
    """The Nano's configuration with the thresholds the cruise speed asks for (the other fields kept):
    T3 the larger of ``trigger3_min_cm`` and :func:`threshold3_needed_cm`, then the paper's 15 cm spacing.

    Parameters
    ----------
    cfg : MissionConfig
    nano : Config or dict
        The Nano's configuration (every field of ``NANO_FIELDS``).

    Returns
    -------
    dict
        Every field of ``NANO_FIELDS``, ready for SET_CONFIG.
    """
    f = nano_fields(nano)
    missing = [k for k in NANO_FIELDS if k not in f]
    if missing:
        raise ValueError(f"nano: the configuration lacks {', '.join(missing)}")
    step = round(TRIGGER_SPACING_M * 100)
    t3 = max(cfg.trigger3_min_cm, threshold3_needed_cm(cfg, f["safety_cm"]))
    return dict(f, threshold1_cm=t3 + 2 * step, threshold2_cm=t3 + step, threshold3_cm=t3)


def preflight_clear_cm(cfg: MissionConfig, nano) -> int:
    """The LIDAR must read beyond this at take-off (cm): threshold 1 + hysteresis + margin."""
    f = nano_fields(nano)
    return f["threshold1_cm"] + f["hysteresis_cm"] + cfg.preflight_margin_cm


def retry_clear_cm(cfg: MissionConfig, nano) -> int:
    """A broken approach backs off until the LIDAR reads this (cm), so the Nano re-arms threshold 1."""
    f = nano_fields(nano)
    return f["threshold1_cm"] + f["hysteresis_cm"] + cfg.retry_margin_cm


def missed_trigger_cm(cfg: MissionConfig, nano) -> int:
    """In cruise, nearer than this (cm) with fewer than three TRIGGERs: the triggers were missed."""
    return nano_fields(nano)["threshold3_cm"] - cfg.missed_trigger_margin_cm
