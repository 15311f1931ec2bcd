"""simnano itself: its profiles, its errors, the live distance feed, the control channel."""

from __future__ import annotations

import json
import os
import pathlib
import signal
import socket
import subprocess
import time

import pytest

from groundstation.protocol import Distance, DistFlag, Trigger
from hilrig.nano import FIRMWARE_ELF, SIMNANO, Profile, SimNano, SimNanoError

PROFILES = sorted((pathlib.Path(__file__).resolve().parents[1] / "profiles").glob("*.txt"))


def simnano(*args, stdin=""):
    return subprocess.run([str(SIMNANO), *args], input=stdin, capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("profile", PROFILES, ids=lambda p: p.name)
def test_shipped_profiles_load(simnano_build, tmp_path, profile):
    r = simnano("--fast", "--no-stdin", "--until", "0.05", "--pty", str(tmp_path / "tty"), "--profile", str(profile),
                str(FIRMWARE_ELF))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "ready" in r.stdout and "bye t=0.05" in r.stdout


def test_shipped_profiles_exist():
    assert {p.name for p in PROFILES} >= {"approach.txt", "noisy_approach.txt", "faults.txt", "impaired_link.txt"}


@pytest.mark.parametrize("text, message", [
    ("1.0 distance 100\n0.5 distance 90\n", "goes backwards"),
    ("0.0 distance\n", "usage: distance CM"),
    ("0.0 distance far\n", "usage: T distance CM"),
    ("0.0 fault sparks on\n", "unknown fault sparks"),
    ("0.0 ber 2\n", "bit error rate: not a number in range"),
    ("x1 reset\n", "unknown command x1"),
    ("0.0 ramp 100 2\n", "use distance keypoints in a profile"),
])
def test_bad_profile_is_one_clear_error_with_its_line(simnano_build, tmp_path, text, message):
    path = tmp_path / "bad.txt"
    path.write_text("noise 1\n" + text)
    r = simnano("--fast", "--no-stdin", "--pty", str(tmp_path / "tty"), "--profile", str(path), str(FIRMWARE_ELF))
    assert r.returncode == 1
    errors = [line for line in r.stdout.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and message in errors[0] and "bad.txt:" in errors[0], r.stdout


def test_missing_firmware_is_a_clear_error(simnano_build, tmp_path):
    r = simnano("--fast", str(tmp_path / "nothing.elf"))
    assert r.returncode == 1 and "cannot read the firmware" in r.stderr and "nothing.elf" in r.stderr


def test_control_channel_answers_and_refuses(simnano_build, tmp_path):
    with SimNano(workdir=tmp_path) as sim:
        assert sim.command("time")[0] == "time t=0.000000"
        with pytest.raises(SimNanoError, match="unknown command"):
            sim.command("fly")
        with pytest.raises(SimNanoError, match="usage: fault NAME on\\|off"):
            sim.command("fault nack maybe")
        t = sim.run(0.25)
        assert t == pytest.approx(0.25, abs=1e-3)
        assert sim.stats()["sim"]["t"] == pytest.approx(0.25, abs=1e-3)
        regs = sim.regs()
        assert regs[0x02] == 0x80 and regs[0x04] == 0x08  # the datasheet's defaults, as the driver wrote them


def test_a_real_time_run_keeps_how_far_it_fell_behind_the_wall_clock(simnano_build, tmp_path):
    """simnano measures its own pacing (hilrig.bench.rigtime decides with it): a run held up for 0.3 s
    (SIGSTOP, as a machine short of CPU would) is at least that far behind once, and says so in the
    stats.json it leaves in its folder when it stops."""
    sim = SimNano(fast=False, speed=1.0, workdir=tmp_path).start()
    try:
        sim.resume()
        time.sleep(0.4)
        calm = sim.stats()["pacing"]
        os.kill(sim.proc.pid, signal.SIGSTOP)
        time.sleep(0.3)
        os.kill(sim.proc.pid, signal.SIGCONT)
        time.sleep(0.4)
    finally:
        sim.stop()
    assert calm["behind_max"] >= 0.0 and calm["resyncs"] >= 0
    pacing = json.loads((tmp_path / "stats.json").read_text())["pacing"]
    assert pacing["behind_max"] >= 0.25 or pacing["resyncs"] >= 1, pacing


def test_live_udp_distance(nano_flight):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    flight = nano_flight(live_udp=port, noise=0.0)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sender.sendto(b"153.2", ("127.0.0.1", port))
        flight.run(0.6)
        sender.sendto(b"not a number", ("127.0.0.1", port))  # ignored, with a note on stderr
        sender.sendto(b"201.0\n", ("127.0.0.1", port))
        flight.run(0.6)
    finally:
        sender.close()
    valid = [d for d in flight.messages(Distance) if d.flags & DistFlag.VALID]
    early = [d.distance_cm for d in valid if d.time_ms < 550]
    late = [d.distance_cm for d in valid if d.time_ms > 800]
    assert early and all(abs(cm - 153) <= 1 for cm in early), early
    assert late and all(abs(cm - 201) <= 1 for cm in late), late


def test_simulated_time_is_reported_and_profile_commands_are_announced(simnano_build, tmp_path):
    profile = Profile().distance(0, 300).at(0.3, "fault zero on").at(0.6, "fault zero off")
    with SimNano(profile=profile, workdir=tmp_path, report=0.1) as sim:
        sim.run(1.0)
        assert sim.time == pytest.approx(1.0, abs=1e-3)
        announced = [(round(e.t, 3), e.fields["command"]) for e in sim.events if e.kind == "profile"]
        assert announced == [(0.3, "fault zero on"), (0.6, "fault zero off")]


def test_profile_builder_orders_lines_and_finds_crossings():
    p = Profile().noise(2.5).approach(250, 100, speed_cm_s=50, start=1.0)
    p.at(0.5, "fault busy on")  # a command before the last keypoint goes in its place
    p.hold(1.0).step(p.end, 300)
    times = [float(line.split()[0]) for line in p.lines]
    assert times == sorted(times)
    assert p.lines[:3] == ["0.000000 noise 2.5", "0.000000 distance 250.000", "0.500000 fault busy on"]
    assert p.crossing_times(150) == [pytest.approx(3.0)]
    assert p.crossing_times(200, approaching=False) == [pytest.approx(5.0)]
    assert p.end == pytest.approx(5.0)
    with pytest.raises(ValueError, match="before the previous one"):
        p.distance(1.0, 50)
    with pytest.raises(ValueError, match="speed_cm_s"):
        p.move_to(80, speed_cm_s=0)


def test_real_time_pacing_holds_while_no_client_has_the_port(simnano_build, tmp_path):
    # Before a ground station opens the pty, its master reports POLLHUP for good; a loop that waited
    # on it raced ahead of real time, so a ground station opening the port later saw nothing until
    # the wall clock caught up. The bound is generous and one-sided: a loaded machine only makes the
    # simulated time smaller, so the test cannot fail by being slow.
    speed = 0.2
    with SimNano(workdir=tmp_path, fast=False, speed=speed, paused=False, report=0.01) as sim:
        t0 = time.monotonic()
        time.sleep(1.0)
        wall = time.monotonic() - t0
        reached = sim.time
    assert 0 < reached <= speed * wall * 1.5 + 0.05, (reached, wall)


def test_benchmark_latency_is_from_the_true_crossing_to_the_last_trigger_byte(tmp_path):
    # a hand-made UART log: the true distance crosses 150 cm at t = 2.0 s (250 -> 50 cm in 2 s from
    # t = 1.0); the raw readings go under 150 at 1.5 s (an outlier: a false trigger for a filterless
    # baseline) and at 2.004 s; the firmware's TRIGGER frame's last byte leaves at 2.025 s
    from groundstation.protocol import encode
    from hilrig.bench.nano import TRIGGER_FRAME_BYTES, analyse

    profile = Profile().distance(0, 250).distance(1.0, 250).distance(3.0, 50)
    frame = encode(Trigger(time_ms=2010, index=1, threshold_cm=150, measured_cm=149), seq=5)
    lines = ["m 1.0000000 250 20", "m 1.5000000 149 20", "m 1.5030000 200 20", "m 2.0040000 149 20"]
    start = 2.025 - (len(frame) - 1) * 0.0002
    lines += [f"u {start + i * 0.0002:.7f} {b:02x}" for i, b in enumerate(frame)]
    log = tmp_path / "uart.log"
    log.write_text("\n".join(lines) + "\n")
    r = analyse(log, profile)
    assert r["count"] == 1
    assert r["latency"][150] == pytest.approx(0.025, abs=1e-6)
    assert r["early"][150] is False
    # the filterless trigger fires on the outlier, half a second early, and is counted as false
    assert r["baseline"][150] == pytest.approx(1.5 + TRIGGER_FRAME_BYTES * 11 / 57600 - 2.0, abs=1e-6)
    assert r["baseline_early"][150] is True
