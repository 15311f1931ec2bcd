"""Start, drive and stop simnano (hil_tests/build/simnano) from Python.

simnano speaks a line protocol on stdin/stdout (docs/hil.md): commands in, "ok CMD" or
"error: ..." out, plus "t SECONDS" time reports and "event ..." lines. ``SimNano`` reads that
output in a thread, keeps the latest simulated time and the events, and turns every command into a
method that waits for its answer.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import queue
import shlex
import subprocess
import tempfile
import threading
import time

from .keys import RIG_KEY, provision

HIL_TESTS = pathlib.Path(__file__).resolve().parents[3]
REPO = HIL_TESTS.parent
SIMNANO = HIL_TESTS / "build" / "simnano"
FIRMWARE_ELF = REPO / "firmware" / "arduino_nano" / "build" / "firmware.elf"
STATS_FILE = "stats.json"     # the last counters of a run with a workdir, written when it stops


class SimNanoError(RuntimeError):
    """simnano refused a command, died, or did not answer in time."""


@dataclasses.dataclass(frozen=True)
class SimEvent:
    """One "event ..." line: ``kind`` ("reset", "hang", "unplugged", ...), its fields, the sim time."""

    kind: str
    fields: dict
    t: float
    wall: float


def build(quiet: bool = True) -> None:
    """``make -C hil_tests build``: simnano, and the firmware when its elf is missing or stale."""
    cmd = ["make", "-C", str(HIL_TESTS), "build"] + (["-s"] if quiet else [])
    result = subprocess.run(cmd, capture_output=True, text=True)
    if result.returncode != 0:
        raise SimNanoError(f"{' '.join(cmd)} failed:\n{result.stdout[-2000:]}{result.stderr[-4000:]}")


def _fields(words):
    out = {}
    for w in words:
        if "=" in w:
            k, v = w.split("=", 1)
            out[k] = v
    return out


class SimNano:
    """The simulated Nano as a process.

    Parameters
    ----------
    profile : path or hilrig.nano.Profile, optional
        The scripted true distance, noise and faults (written to ``workdir`` when a Profile).
    fast : bool
        As fast as possible (tests) rather than real time (flights).
    paused : bool
        Start paused, so that a reader can open the pty before the BOOT frame goes out; then
        ``resume()`` or ``run(seconds)``.
    eeprom : path, optional
        EEPROM file, loaded at start and saved on change (it survives AVR resets either way). A
        missing file is created holding ``link_key``; without one, ``workdir/eeprom.bin`` is.
    link_key : bytes or None
        The link key the simulated Nano holds (``hilrig.nano.RIG_KEY`` by default; None: a blank
        EEPROM, no key, every command refused).
    pair_jumper : bool
        The PAIR jumper is in at boot: the firmware opens its pairing window.
    workdir : path, optional
        Where the pty symlink (``port``) and the logs go; a temporary folder by default.
    **options
        Other simnano options: seed, noise, ber, drop, burst=(p, length), latency_ms, live_udp,
        until, report, uart_log, speed.
    """

    def __init__(self, *, profile=None, fast=True, paused=True, eeprom=None, workdir=None,
                 firmware=None, binary=None, seed=1, noise=None, ber=None, drop=None, burst=None,
                 latency_ms=None, live_udp=None, until=None, report=0.05, uart_log=None, speed=None,
                 start_timeout=10.0, link_key=RIG_KEY, pair_jumper=False):
        self._own_dir = None
        if workdir is None:
            self._own_dir = tempfile.TemporaryDirectory(prefix="simnano-")
            workdir = self._own_dir.name
        self.workdir = pathlib.Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.port = str(self.workdir / "ttyNANO")
        self.binary = pathlib.Path(binary or SIMNANO)
        self.firmware = pathlib.Path(firmware or FIRMWARE_ELF)
        if profile is not None and hasattr(profile, "write"):
            profile = profile.write(self.workdir / "profile.txt")
        self.profile = profile
        self.uart_log = uart_log
        self.link_key = link_key
        if eeprom is None and link_key is not None:
            eeprom = self.workdir / "eeprom.bin"
        if eeprom is not None and link_key is not None:
            provision(eeprom, link_key)
        self.eeprom = eeprom
        args = [str(self.binary), "--pty", self.port, "--seed", str(seed), "--report", str(report)]
        if fast:
            args.append("--fast")
        elif speed is not None:
            args += ["--speed", str(speed)]
        if paused:
            args.append("--paused")
        if pair_jumper:
            args.append("--pair-jumper")
        if profile is not None:
            args += ["--profile", str(profile)]
        if eeprom is not None:
            args += ["--eeprom", str(eeprom)]
        for flag, value in (("--noise", noise), ("--ber", ber), ("--drop", drop),
                            ("--latency", latency_ms), ("--live-udp", live_udp), ("--until", until),
                            ("--uart-log", uart_log)):
            if value is not None:
                args += [flag, str(value)]
        if burst is not None:
            args += ["--burst", f"{burst[0]}:{int(burst[1])}"]
        args.append(str(self.firmware))
        self.args = args
        self.start_timeout = start_timeout
        self.proc = None
        self.time = 0.0
        self.events: list[SimEvent] = []
        self.pty_name = None
        self._lines = []           # answer lines of the command in flight
        self._answers = queue.Queue()
        self._cond = threading.Condition()
        self._cmd_lock = threading.Lock()
        self._paused_at = []
        self._reader = None
        self._stderr = []
        self.exit_code = None

    # ------------------------------------------------------------------------------------------
    def start(self) -> "SimNano":
        if not self.binary.exists():
            raise SimNanoError(f"{self.binary} is missing: run make -C hil_tests build")
        if not self.firmware.exists():
            raise SimNanoError(f"{self.firmware} is missing: run make -C firmware/arduino_nano")
        self.proc = subprocess.Popen(self.args, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, bufsize=1)
        self._ready = threading.Event()
        self._reader = threading.Thread(target=self._read, name="simnano-stdout", daemon=True)
        self._reader.start()
        threading.Thread(target=self._read_stderr, name="simnano-stderr", daemon=True).start()
        if not self._ready.wait(self.start_timeout) or self.proc.poll() is not None:
            self.stop()
            raise SimNanoError(f"simnano did not start: {' '.join(map(shlex.quote, self.args))}\n"
                               f"{''.join(self._stderr)[-2000:]}")
        return self

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def _read_stderr(self):
        for line in self.proc.stderr:
            self._stderr.append(line)
            del self._stderr[:-200]

    def _read(self):
        for raw in self.proc.stdout:
            line = raw.rstrip("\n")
            words = line.split()
            if not words:
                continue
            head = words[0]
            with self._cond:
                if head == "t" and len(words) == 2:
                    self.time = float(words[1])
                elif head == "event":
                    f = _fields(words[2:])
                    t = float(f.get("t", self.time))
                    self.time = max(self.time, t)
                    self.events.append(SimEvent(words[1], f, t, time.monotonic()))
                elif head == "paused":
                    t = float(_fields(words[1:]).get("t", self.time))
                    self.time = max(self.time, t)
                    self._paused_at.append(t)
                elif head == "pty":
                    self.pty_name = words[1]
                elif head == "ready":
                    self._lines = []
                    self._ready.set()
                elif head == "profile":
                    t = float(_fields(words[1:2]).get("t", self.time))
                    self.events.append(SimEvent("profile", {"command": " ".join(words[2:])}, t,
                                                time.monotonic()))
                elif head in ("ok", "error:"):
                    self._answers.put((head == "ok", line, self._lines))
                    self._lines = []
                elif head == "bye":
                    self.time = max(self.time, float(_fields(words[1:]).get("t", self.time)))
                else:
                    self._lines.append(line)
                self._cond.notify_all()
        with self._cond:
            self._answers.put((False, "error: simnano exited", self._lines))
            self._cond.notify_all()

    # ------------------------------------------------------------------------------------------
    def command(self, line: str, timeout: float = 10.0) -> list[str]:
        """Sends one command and returns the lines it printed before its "ok"."""
        if self.proc is None or self.proc.poll() is not None:
            raise SimNanoError(f"simnano is not running (command {line!r}){self._stderr_tail()}")
        with self._cmd_lock:
            try:
                self.proc.stdin.write(line + "\n")
                self.proc.stdin.flush()
            except (BrokenPipeError, ValueError) as exc:
                raise SimNanoError(f"simnano is gone (command {line!r}): {exc}") from None
            try:
                ok, answer, lines = self._answers.get(timeout=timeout)
            except queue.Empty:
                raise SimNanoError(f"simnano did not answer {line!r} within {timeout} s") from None
        if not ok:
            raise SimNanoError(f"simnano refused {line!r}: {answer}{self._stderr_tail()}")
        return lines

    def _stderr_tail(self):
        tail = "".join(self._stderr)[-1000:]
        return f"\n{tail}" if tail else ""

    def wait_time(self, t: float, timeout: float = 60.0) -> float:
        """Blocks until the simulated time reaches ``t`` seconds; returns it."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self.time < t:
                left = deadline - time.monotonic()
                if left <= 0 or self.proc.poll() is not None:
                    raise SimNanoError(f"simulated time {self.time:.3f} s did not reach {t:.3f} s")
                self._cond.wait(min(left, 0.2))
        return self.time

    def wait_event(self, kind: str, *, after: float = -1.0, timeout: float = 30.0, **fields) -> SimEvent:
        """The first event of ``kind`` at simulated time > ``after`` whose fields match."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                for e in self.events:
                    if e.kind == kind and e.t > after and all(e.fields.get(k) == v for k, v in fields.items()):
                        return e
                left = deadline - time.monotonic()
                if left <= 0 or self.proc.poll() is not None:
                    raise SimNanoError(f"no {kind} event {fields or ''} after t={after}")
                self._cond.wait(min(left, 0.2))

    # ------------------------------------------------------------------------------------------
    def run(self, seconds: float, timeout: float = 120.0) -> float:
        """Runs ``seconds`` of simulated time from now, then pauses; returns the time reached."""
        n = len(self._paused_at)
        self.command(f"run {seconds:.6f}")
        deadline = time.monotonic() + timeout
        with self._cond:
            while len(self._paused_at) <= n:
                left = deadline - time.monotonic()
                if left <= 0 or self.proc.poll() is not None:
                    raise SimNanoError(f"run {seconds}: did not pause (time {self.time:.3f})")
                self._cond.wait(min(left, 0.2))
            return self._paused_at[-1]

    def resume(self):
        self.command("resume")

    def pause(self):
        self.command("pause")

    def distance(self, cm: float):
        """The true distance jumps to ``cm`` now (replaces the profile's distance from now on)."""
        self.command(f"distance {cm:.3f}")

    def ramp(self, cm: float, seconds: float):
        self.command(f"ramp {cm:.3f} {seconds:.6f}")

    def fault(self, name: str, on: bool = True):
        self.command(f"fault {name} {'on' if on else 'off'}")

    def clear_faults(self):
        self.command("fault clear")

    def reset(self):
        """Pulls the AVR's reset pin (the sensor keeps its power)."""
        self.command("reset")

    def power_cycle(self):
        self.command("power")

    def hang(self):
        """Locks the CPU in a loop with interrupts off: only the watchdog gets it out."""
        self.command("hang")

    def unplug(self):
        self.command("unplug")

    def replug(self):
        self.command("replug")

    def impair(self, *, ber=None, drop=None, burst=None, latency_ms=None):
        if ber is not None:
            self.command(f"ber {ber:g}")
        if drop is not None:
            self.command(f"drop {drop:g}")
        if burst is not None:
            self.command(f"burst {burst[0]:g} {int(burst[1])}")
        if latency_ms is not None:
            self.command(f"latency {latency_ms:g}")

    def stats(self) -> dict:
        """{"sim": {...}, "lidar": {...}, "link": {...}}, numbers where they are numbers."""
        out = {}
        for line in self.command("stats"):
            words = line.split()
            fields = {}
            for k, v in _fields(words[1:]).items():
                try:
                    fields[k] = int(v)
                except ValueError:
                    try:
                        fields[k] = float(v)
                    except ValueError:
                        fields[k] = v
            out[words[0]] = fields
        return out

    def regs(self) -> dict:
        """The sensor's configuration registers, {address: value}."""
        line = self.command("regs")[0]
        return {int(k, 16): int(v, 16) for k, v in (w.split("=") for w in line.split()[1:])}

    def _keep_stats(self) -> None:
        # A run in a folder of its own keeps its last counters there (stats.json): the pacing's
        # figures say whether the simulation kept real time (hilrig.bench.rigtime).
        if self._own_dir is not None:
            return
        try:
            (self.workdir / STATS_FILE).write_text(json.dumps(self.stats(), indent=1))
        except (SimNanoError, OSError, ValueError, IndexError):
            pass

    def stop(self, timeout: float = 5.0) -> int | None:
        """Quits simnano (saving its EEPROM file), killing it if it does not go."""
        proc = self.proc
        if proc is None:
            return self.exit_code
        if proc.poll() is None:
            self._keep_stats()
            try:
                proc.stdin.write("quit\n")
                proc.stdin.flush()
            except (BrokenPipeError, ValueError, OSError):
                pass
            try:
                proc.wait(timeout)
            except subprocess.TimeoutExpired:
                proc.terminate()
                try:
                    proc.wait(2)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
        if self._reader is not None:
            self._reader.join(2)
        for stream in (proc.stdin, proc.stdout, proc.stderr):
            try:
                stream.close()
            except (OSError, ValueError):
                pass
        self.exit_code = proc.returncode
        self.proc = None
        if self._own_dir is not None:
            self._own_dir.cleanup()
            self._own_dir = None
        return self.exit_code

    @property
    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def __repr__(self):
        return f"SimNano(port={self.port!r}, t={self.time:.3f}, running={self.running})"

