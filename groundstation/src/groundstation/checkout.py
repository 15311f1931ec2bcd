"""The bench check-out before a first flight: every part of the system, the drone on the ground.

The motors are never started: the drone is only listened to (navdata, video, its configuration);
no take-off is ever sent. Each step says what it expects, what it measured, and pass or fail:

``radio``        PING round trips and frame loss over ``seconds`` (30 s by default)
``lidar rate``   DISTANCE messages per second against the Nano's configured rate, valid readings, signal
``lidar wall``   a steady reading against a wall at the distance the user types in
``triggers``     the user walks a board toward the LIDAR: TRIGGER 1, 2, 3 in order, each at its threshold
``re-arm``       SET_MODE ACTIVE after the third trigger: ACK and MODE ACTIVE
``drone``        navdata (state landed, battery), the firmware version from the drone's configuration
``video``        the frame rate, the arrival jitter, and the latency the frame selection will use
``camera file``  the distance-ratio template the vision will use (a FILE.json from calibrate, or built in)

The report is saved as JSON (``checkout.json``) for the flight folder. The thresholds below are the
numbers a step passes on; each has its reason.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import pathlib
import shutil
import statistics
import time
from typing import Callable

from .errors import GroundStationError, LinkError
from .logsetup import stamps

RTT_MAX_MS = 100.0          # median PING round trip: 2 frames at 57600 baud + XBee ~ 20-40 ms; 100 ms is trouble
FRAME_LOSS_MAX = 0.01       # a TRIGGER is sent 3 times: 1 % loss leaves 1e-6 chance of losing all three
PING_PERIOD_S = 0.5
RATE_TOLERANCE = 0.2        # DISTANCE rate within 20 % of the configured one
VALID_MIN = 0.9             # share of valid LIDAR readings while pointed at something in range
# LIDAR-Lite v3 peak correlation (0..255): under ~20 the return is weak (dark or angled target, dirty lens)
SIGNAL_MIN = 20
WALL_SECONDS = 3.0
WALL_NOISE_MAX_CM = 3.0     # standard deviation of the filtered reading against a still wall
WALL_ERROR_CM = 5.0         # |median - typed| allowed: LIDAR-Lite v3 is +-2.5 cm over 1 m, plus the tape measure
WALL_ERROR_FRACTION = 0.03  # ... or 3 % of the distance, whichever is larger
TRIGGER_BAND_CM = 10        # a TRIGGER's measured distance: at most this far under its threshold
TRIGGER_TIMEOUT_S = 60.0
VIDEO_SECONDS = 3.0
VIDEO_FPS_MIN = 12.0        # the cruise speed limit assumes 15 fps or more (mission.config.max_cruise_speed)
VIDEO_JITTER_MAX_MS = 150.0  # arrival delay spread: the frame selection's error beyond the fixed latency


@dataclasses.dataclass
class Step:
    """One check: its name, what it expects, what it measured, and whether that passes."""

    name: str
    expected: str
    measured: str
    passed: bool
    values: dict = dataclasses.field(default_factory=dict)

    def line(self) -> str:
        verdict = "PASS" if self.passed else "FAIL"
        return f"{verdict}  {self.name:<12} expected {self.expected}; measured {self.measured}"


@dataclasses.dataclass
class CheckoutReport:
    """Every step of a check-out, and where it ran."""

    port: str
    address: str
    steps: list
    started: dict

    @property
    def ok(self) -> bool:
        return bool(self.steps) and all(s.passed for s in self.steps)

    def as_dict(self) -> dict:
        return {"port": self.port, "address": self.address, "started": self.started, "finished": stamps(),
                "ok": self.ok, "steps": [dataclasses.asdict(s) for s in self.steps]}

    def save(self, path) -> pathlib.Path:
        path = pathlib.Path(path)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(self.as_dict(), indent=1))
        except OSError as exc:
            raise GroundStationError(f"cannot write {path}: {exc.strerror or exc}") from None
        return path


log = logging.getLogger(__name__)

#: The name of the copied check-out result inside a flight folder.
FLIGHT_CHECKOUT_NAME = "checkout.json"


def newest_checkout(folder) -> tuple[pathlib.Path, dict] | None:
    """The newest ``checkout-*.json`` in ``folder`` (by modification time) and its content, or None.

    A file that is not a check-out report (unreadable, not JSON, no ``ok``) is skipped with a
    warning: an old broken file must not stop a flight.
    """
    try:
        candidates = sorted(pathlib.Path(folder).glob("checkout-*.json"), key=lambda p: p.stat().st_mtime,
                            reverse=True)
    except OSError:
        return None
    for path in candidates:
        try:
            result = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            log.warning("checkout: %s skipped, it is not a readable check-out report (%s)", path, exc)
            continue
        if isinstance(result, dict) and isinstance(result.get("ok"), bool):
            return path, result
        log.warning("checkout: %s skipped, it is not a check-out report (no ok)", path)
    return None


def checkout_header(found) -> dict:
    """The flight header's fields naming the check-out ``found`` by :func:`newest_checkout` (or none)."""
    if found is None:
        return {"checkout": None}
    path, result = found
    finished = result.get("finished") if isinstance(result.get("finished"), dict) else {}
    return {"checkout": {"file": FLIGHT_CHECKOUT_NAME, "source": str(path), "ok": result["ok"],
                         "finished": finished.get("wall")}}


def copy_checkout(found, flight_folder) -> pathlib.Path | None:
    """Copies the check-out ``found`` into ``flight_folder`` as ``checkout.json``; None when there is none.

    ``GroundStationError`` when it cannot be written."""
    if found is None:
        return None
    target = pathlib.Path(flight_folder) / FLIGHT_CHECKOUT_NAME
    try:
        shutil.copyfile(found[0], target)
    except OSError as exc:
        raise GroundStationError(f"cannot copy {found[0]} into {target}: {exc.strerror or exc}") from None
    log.info("checkout: %s copied into the flight folder (%s)", found[0], "passed" if found[1]["ok"] else "FAILED")
    return target


class _Messages:
    """The Nano's messages seen so far, by type, pumped from the link's queue in the calling thread."""

    def __init__(self, link):
        self.link = link
        self.items = []

    def pump(self, wait: float = 0.0):
        item = self.link.get(timeout=wait) if wait > 0 else None
        new = ([item] if item is not None else []) + self.link.drain()
        self.items.extend(new)
        return new

    def of(self, name: str, since: float = float("-inf")):
        return [i for i in self.items if type(i.message).NAME == name and i.arrival >= since]


def _median(values):
    return statistics.median(values) if values else None


class Checkout:
    """Runs the steps against an open ``link`` and a drone factory; ``ask(prompt) -> str`` and ``say(text)``
    talk to the user (the command line passes ``input`` and ``print``; tests answer for the user).

    Parameters
    ----------
    link : groundstation.link.Link
        Open link to the Nano.
    open_drone : callable
        ``open_drone() -> ARDrone`` connected, video on; never told to take off here.
    settings : groundstation.settings.Settings
        The camera's template and latency, the battery limit.
    seconds : float
        Length of the radio test (30 s by default on the command line).
    """

    def __init__(self, link, open_drone: Callable, settings, *, seconds: float = 30.0, ask=input, say=print,
                 trigger_timeout: float = TRIGGER_TIMEOUT_S, command_timeout: float = 0.5):
        self.link = link
        self.open_drone = open_drone
        self.settings = settings
        self.seconds = float(seconds)
        self.ask = ask
        self.say = say
        self.trigger_timeout = float(trigger_timeout)
        self.command_timeout = float(command_timeout)
        self.msgs = _Messages(link)
        self.config = None

    # -- the Nano ------------------------------------------------------------------------------
    def _nano_config(self):
        from .protocol import Config, GetConfig

        ack = self.link.commander.send(GetConfig(), timeout=self.command_timeout).check()
        item = self.link.wait_for(Config, timeout=max(2.0, 4 * self.command_timeout),
                                  predicate=lambda m: m.time_ms >= ack.time_ms)
        self.msgs.items.append(item)
        return item.message

    def radio(self) -> list[Step]:
        """PINGs every half second for ``seconds``; the DISTANCE messages of that time give the LIDAR's rate."""
        from .protocol import Ping

        self.config = self._nano_config()
        before = dict(self.link.stats)
        start = time.monotonic()
        self.msgs.pump()
        rtts, failed, sent = [], 0, 0
        self.say(f"radio: {self.seconds:g} s of PINGs and the Nano's messages...")
        while time.monotonic() - start < self.seconds:
            t0 = time.monotonic()
            sent += 1
            try:
                self.link.commander.send(Ping(), timeout=self.command_timeout, retries=0).check()
                rtts.append((time.monotonic() - t0) * 1000.0)
            except LinkError:
                failed += 1
            while time.monotonic() - t0 < PING_PERIOD_S:
                self.msgs.pump(wait=max(0.01, PING_PERIOD_S - (time.monotonic() - t0)))
        elapsed = time.monotonic() - start
        after = self.link.stats
        delta = {k: after.get(k, 0) - before.get(k, 0) for k in ("frames_ok", "lost", "crc_errors", "bad_length",
                                                                   "unknown_msgid", "version_mismatch")}
        rejected = sum(delta[k] for k in ("crc_errors", "bad_length", "unknown_msgid", "version_mismatch"))
        total = delta["frames_ok"] + delta["lost"] + rejected
        loss = (delta["lost"] + rejected) / total if total else 1.0
        med = _median(rtts)
        radio = Step(
            "radio", f"every PING answered, median round trip <= {RTT_MAX_MS:.0f} ms, frame loss <= "
                     f"{FRAME_LOSS_MAX:.0%} over {self.seconds:g} s",
            (f"{len(rtts)}/{sent} PINGs answered" + (f", round trip min {min(rtts):.1f} / median {med:.1f} / "
                                                     f"max {max(rtts):.1f} ms" if rtts else "")
             + f"; {delta['frames_ok']} frames, {delta['lost']} lost, {rejected} rejected (loss {loss:.2%})"),
            bool(rtts) and failed == 0 and med <= RTT_MAX_MS and loss <= FRAME_LOSS_MAX,
            {"pings": sent, "answered": len(rtts), "rtt_ms": [round(r, 2) for r in rtts], "frame_loss": loss, **delta})
        distances = self.msgs.of("DISTANCE", since=start)
        # the rate on the Nano's own clock (its time_ms), as the firmware keeps it; the laptop's share
        # of it is the radio step's frame loss
        nano_ms = [d.message.time_ms for d in distances]
        span_s = (max(nano_ms) - min(nano_ms)) / 1000.0 if len(nano_ms) > 1 else 0.0
        rate = (len(nano_ms) - 1) / span_s if span_s > 0 else 0.0
        want = self.config.distance_rate_hz
        valid = [d for d in distances if int(d.message.flags) & 1]
        share = len(valid) / len(distances) if distances else 0.0
        signal = _median([d.message.signal for d in valid])
        lidar = Step(
            "lidar rate", f"{want} DISTANCE/s (+-{RATE_TOLERANCE:.0%}, the Nano's rate), >= {VALID_MIN:.0%} valid, "
                          f"median signal >= {SIGNAL_MIN}",
            f"{rate:.1f}/s on the Nano's clock ({len(distances)} in {elapsed:.1f} s here), {share:.0%} valid, "
            f"median signal {signal if signal is not None else '-'}",
            want > 0 and abs(rate - want) <= RATE_TOLERANCE * want and share >= VALID_MIN
            and signal is not None and signal >= SIGNAL_MIN,
            {"rate_hz": round(rate, 2), "configured_hz": want, "valid_share": share, "signal_median": signal})
        return [radio, lidar]

    def _ask_cm(self, prompt: str) -> float | None:
        for _ in range(3):
            text = self.ask(prompt).strip()
            try:
                value = float(text)
            except ValueError:
                self.say(f"  {text!r} is not a number of cm")
                continue
            if 10.0 <= value <= 4000.0:
                return value
            self.say(f"  {value:g} cm is outside what the LIDAR measures (10 to 4000 cm)")
        return None

    def lidar_wall(self) -> Step:
        typed = self._ask_cm("lidar: point the LIDAR square at a flat wall 1 to 4 m away; its distance in cm? ")
        expected = (f"the typed distance +-{WALL_ERROR_CM:g} cm (or {WALL_ERROR_FRACTION:.0%}), noise <= "
                    f"{WALL_NOISE_MAX_CM:g} cm, >= {VALID_MIN:.0%} valid over {WALL_SECONDS:g} s")
        if typed is None:
            return Step("lidar wall", expected, "no distance typed", False)
        start = time.monotonic()
        while time.monotonic() - start < WALL_SECONDS:
            self.msgs.pump(wait=0.1)
        readings = self.msgs.of("DISTANCE", since=start)
        valid = [d.message.distance_cm for d in readings if int(d.message.flags) & 1]
        share = len(valid) / len(readings) if readings else 0.0
        if len(valid) < 2:
            return Step("lidar wall", expected, f"{len(readings)} readings, {len(valid)} valid", False,
                        {"typed_cm": typed})
        med, noise = statistics.median(valid), statistics.pstdev(valid)
        allowed = max(WALL_ERROR_CM, WALL_ERROR_FRACTION * typed)
        return Step("lidar wall", expected,
                    f"median {med:.1f} cm ({med - typed:+.1f} cm), noise {noise:.1f} cm, {share:.0%} valid "
                    f"({len(readings)} readings)",
                    abs(med - typed) <= allowed and noise <= WALL_NOISE_MAX_CM and share >= VALID_MIN,
                    {"typed_cm": typed, "median_cm": med, "noise_cm": round(noise, 2), "valid_share": share})

    def triggers(self) -> list[Step]:
        from .protocol import Mode, OpMode, SetMode

        c = self.config or self._nano_config()
        thresholds = (c.threshold1_cm, c.threshold2_cm, c.threshold3_cm)
        self.link.commander.send(SetMode(mode=OpMode.ACTIVE), timeout=self.command_timeout).check()   # armed
        self.ask(f"triggers: hold a board more than {thresholds[0] + 20} cm in front of the LIDAR, press Enter, "
                 f"then walk it slowly (about 20 cm/s) toward the LIDAR to under {thresholds[2] - 10} cm ")
        start = time.monotonic()
        seen = []
        passive = None
        while time.monotonic() - start < self.trigger_timeout and (len(seen) < 3 or passive is None):
            for item in self.msgs.pump(wait=0.1):
                m = item.message
                if type(m).NAME == "TRIGGER" and (m.index, m.time_ms) not in [(s.index, s.time_ms) for s in seen]:
                    seen.append(m)
                    self.say(f"  TRIGGER {m.index} at {m.measured_cm} cm (threshold {m.threshold_cm} cm)")
                elif isinstance(m, Mode) and int(m.mode) == int(OpMode.PASSIVE) and len(seen) >= 3:
                    passive = m
        order = [m.index for m in seen]
        in_band = all(thresholds[m.index - 1] - TRIGGER_BAND_CM <= m.measured_cm <= thresholds[m.index - 1]
                      for m in seen if 1 <= m.index <= 3)
        step = Step(
            "triggers", f"TRIGGER 1, 2, 3 in order at {', '.join(map(str, thresholds))} cm (each at most "
                        f"{TRIGGER_BAND_CM} cm under), then PASSIVE, within {self.trigger_timeout:g} s",
            ("none" if not seen else ", ".join(f"TRIGGER {m.index} at {m.measured_cm} cm" for m in seen))
            + ("; then PASSIVE" if passive is not None else "; no PASSIVE"),
            order == [1, 2, 3] and in_band and passive is not None,
            {"triggers": [{"index": m.index, "measured_cm": m.measured_cm, "threshold_cm": m.threshold_cm,
                           "time_ms": m.time_ms} for m in seen], "thresholds_cm": list(thresholds)})
        ack = self.link.commander.send(SetMode(mode=OpMode.ACTIVE), timeout=self.command_timeout).check()
        try:
            mode = self.link.wait_for(Mode, timeout=2.0, predicate=lambda m: m.time_ms >= ack.time_ms).message
            name, reason = getattr(mode.mode, "name", mode.mode), getattr(mode.reason, "name", mode.reason)
            measured = f"ACK, MODE {name} ({reason})"
            ok = int(mode.mode) == int(OpMode.ACTIVE)
        except LinkError as exc:
            measured, ok = f"ACK, but {exc}", False
        rearm = Step("re-arm", "SET_MODE ACTIVE answered by ACK and MODE ACTIVE", measured, ok)
        return [step, rearm]

    # -- the drone ------------------------------------------------------------------------------
    def drone(self) -> list[Step]:
        from .drone.navdata import ControlState

        try:
            drone = self.open_drone()
        except GroundStationError as exc:
            return [Step("drone", "navdata, landed, battery, firmware version", str(exc), False),
                    Step("video", "frames from the drone", "no drone", False)]
        try:
            nav = drone.wait_navdata(lambda n: n.demo is not None, timeout=3.0)
            d = nav.demo
            control = d.control_state.name if isinstance(d.control_state, ControlState) else str(d.control_state)
            version = _firmware_version(drone)
            battery_min = self.settings.get("mission", "preflight_battery_pct")
            drone_step = Step(
                "drone", f"navdata, state LANDED (motors off), battery >= {battery_min:g} %, firmware version known",
                f"control {control}, battery {d.battery_percent} %, firmware {version or 'unknown'}",
                control == "LANDED" and d.battery_percent >= battery_min and version is not None,
                {"control": control, "battery_percent": d.battery_percent, "firmware": version})
            video_step = self._video(drone)
        except GroundStationError as exc:
            drone_step = Step("drone", "navdata, landed, battery, firmware version", str(exc), False)
            video_step = Step("video", "frames from the drone", "not measured", False)
        finally:
            drone.close()
        return [drone_step, video_step]

    def _video(self, drone) -> Step:
        latency_ms = self.settings.get("camera", "video_latency_ms")
        expected = (f">= {VIDEO_FPS_MIN:g} frames/s, arrival jitter <= {VIDEO_JITTER_MAX_MS:g} ms; the frame "
                    f"selection uses a latency of {latency_ms:g} ms")
        try:
            drone.wait_frame(timeout=3.0)
        except GroundStationError as exc:
            return Step("video", expected, str(exc), False)
        start_total, start = drone.video.total, time.monotonic()
        time.sleep(VIDEO_SECONDS)
        elapsed = time.monotonic() - start
        frames = [f for f in drone.video.snapshot() if f.arrival >= start]
        fps = (drone.video.total - start_total) / elapsed
        delays = [f.arrival - f.timestamp_ms / 1000.0 for f in frames]
        jitter = (max(delays) - min(delays)) * 1000.0 if len(delays) > 1 else None
        return Step("video", expected,
                    f"{fps:.1f} frames/s, jitter {'-' if jitter is None else f'{jitter:.0f} ms'}; latency used "
                    f"{drone.selector.latency * 1000:.0f} ms",
                    fps >= VIDEO_FPS_MIN and jitter is not None and jitter <= VIDEO_JITTER_MAX_MS,
                    {"fps": round(fps, 2), "jitter_ms": None if jitter is None else round(jitter, 1),
                     "latency_used_ms": round(drone.selector.latency * 1000, 1)})

    # -- the camera file -------------------------------------------------------------------------
    def camera_file(self) -> Step:
        template = self.settings.get("camera", "template")
        expected = ("the template loads (a FILE.json from groundstation calibrate for this camera, or built in), "
                    "and the lens calibration (a CAMERA.json from groundstation calibrate-camera, or built in)")
        try:
            from .vision import get_template

            t = get_template(template)
        except (GroundStationError, ValueError, OSError) as exc:
            return Step("camera file", expected, f"{template}: {exc}", False)
        kind = "calibrated file" if str(template).lower().endswith(".json") else "built in, not calibrated"
        calibration = self.settings.get("camera", "calibration")
        try:
            from .vision import get_camera

            lens = get_camera(calibration, 640, 360, self.settings.get("camera", "hfov_deg"))
        except (GroundStationError, ValueError, OSError) as exc:
            return Step("camera file", expected, f"calibration {calibration}: {exc}", False)
        return Step("camera file", expected, f"{template} ({kind}: {t.name}), hfov "
                                             f"{self.settings.get('camera', 'hfov_deg'):g} deg, lens {lens.name}", True,
                    {"template": str(template), "name": t.name, "calibration": str(calibration), "lens": lens.name})

    def run(self, *, port: str = "", address: str = "") -> CheckoutReport:
        """Every step in order; a step that cannot run (the Nano gone, a refused command) is a FAIL with
        the reason, and the check-out goes on with the next."""
        report = CheckoutReport(port, address, [], stamps())
        parts = (("radio", self.radio), ("lidar wall", self.lidar_wall), ("triggers", self.triggers),
                 ("drone", self.drone), ("camera file", self.camera_file))
        for name, part in parts:
            try:
                result = part()
            except GroundStationError as exc:
                result = Step(name, "the step runs", f"error: {exc}", False)
            for step in result if isinstance(result, list) else [result]:
                report.steps.append(step)
                self.say(step.line())
        return report


def _firmware_version(drone, timeout: float = 2.0) -> str | None:
    """The drone's ``general:num_version_soft`` from its configuration file (AT*CTRL=4, TCP 5559)."""
    import socket

    from .drone import at

    try:
        sock = socket.create_connection((drone.address, 5559), timeout=timeout)
    except OSError:
        return None
    try:
        drone.commands.send_once(lambda seq: at.ctrl(seq, at.CTRL_CFG_GET))
        deadline, data = time.monotonic() + timeout, b""
        sock.settimeout(0.2)
        while time.monotonic() < deadline and b"num_version_soft" not in data:
            try:
                chunk = sock.recv(4096)
            except socket.timeout:
                continue
            except OSError:
                break
            if not chunk:
                break
            data += chunk
        time.sleep(0.2)
        try:
            data += sock.recv(65536)
        except OSError:
            pass
    finally:
        sock.close()
    for line in data.decode("ascii", "replace").splitlines():
        key, _, value = line.partition("=")
        if key.strip() == "general:num_version_soft":
            return value.strip()
    return None
