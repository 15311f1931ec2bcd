"""The rig's and the build's command lines: hilrig.bench's help, the demo's summary, the firmware
Makefile's BOOTLOADER check and port finding, and the field laptop's `make ground-station`."""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys
import types

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
FIRMWARE = ROOT / "firmware" / "arduino_nano"


def test_bench_help_lists_the_benchmarks_and_exits_0():
    out = subprocess.run([sys.executable, "-m", "hilrig.bench", "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    for name in ("nano", "vision", "video", "simdrone", "mission", "all", "-v, --verbose", "-q, --quiet"):
        assert name in out.stdout, name


def test_bench_usage_errors(capsys):
    from hilrig.bench.__main__ import main

    for argv in ([], ["bogus"]):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
    assert main(["all", "--runs", "2"]) == 2
    err = capsys.readouterr().err
    assert "give a benchmark NAME" in err and "invalid choice: 'bogus'" in err and "no options" in err


def test_bench_passes_options_to_the_benchmark_and_keeps_v_for_itself(monkeypatch):
    from hilrig.bench import __main__ as bench

    seen = {}
    fake = types.SimpleNamespace(main=lambda argv: seen.setdefault("argv", argv) and 0)
    monkeypatch.setattr(bench.importlib, "import_module", lambda name: fake)
    assert bench.main(["nano", "-v", "--runs", "3"]) == 0
    assert seen["argv"] == ["--runs", "3"]


def _result(tmp_path, **checks):
    folder = tmp_path / "flight"
    folder.mkdir()
    (folder / "flight.jsonl").write_text('{"t": null, "kind": "header"}\n{"t": 4.5, "kind": "summary"}\n')
    (folder / "trajectory.png").write_bytes(b"")
    base = {"scenario": "side-1-left-d0", "preferred_side": "right", "free_sides": ["right"], "triggers": [1],
            "frames": [], "side": None, "side_free": False, "side_preferred": False, "confidence": None,
            "rearm_ack": False, "final_true_position": {"x": 3.0, "y": 0.0, "z": 0.0}, "goal_x": 9.0, "start_x": 1.0,
            "past_obstacle": False, "max_true_offset_m": 0.0, "min_gap_beside_obstacle_m": None, "collisions": [],
            "outcome": "landed", "reason": "the link to the Nano was lost"}
    base.update(checks)
    return types.SimpleNamespace(checks=base, folder=folder, ok=False, summary={})


def test_demo_summary_of_an_aborted_flight_says_only_what_is_true(tmp_path):
    from hilrig.demo import summary_lines

    text = "\n".join(summary_lines(_result(tmp_path)))
    assert "decision None" not in text and "confidence None" not in text
    assert "decision        none taken" in text
    assert "outcome         landed: the link to the Nano was lost" in text
    assert "flight folder   " + str(tmp_path / "flight") + " (flight.jsonl, trajectory.png)" in text
    assert "trigger1-3.png" not in text and "decision.png" not in text


def test_demo_summary_does_not_repeat_the_outcome(tmp_path):
    from hilrig.demo import summary_lines

    text = "\n".join(summary_lines(_result(tmp_path, outcome="goal reached", reason="goal reached", side="right",
                                           side_free=True, side_preferred=True, confidence=0.8123)))
    assert "outcome         goal reached\n" in text + "\n" and "goal reached: goal reached" not in text
    assert "decision        right (confidence 0.81): free and preferred" in text


def test_demo_summary_says_why_a_flight_fails(tmp_path):
    from hilrig.demo import summary_lines

    text = "\n".join(summary_lines(_result(tmp_path)))
    assert "RESULT          FAIL: the goal was not reached (landed); not landed" in text
    # example-cluttered: the goal reached round a side the scene's geometry calls blocked (a pole in its lane)
    passage = {"box": "frontal", "passed": True, "side": "left", "free_sides": ["right"], "side_free": False}
    (tmp_path / "cluttered").mkdir()
    text = "\n".join(summary_lines(_result(tmp_path / "cluttered", outcome="goal reached", side="left",
                                           obstacles=[passage], landed=True)))
    assert "RESULT          FAIL: frontal passed on the left, not a free side of the scene (free: right)" in text


def test_sim_summary_as_json(tmp_path):
    from hilrig.demo import summary_json

    d = summary_json(_result(tmp_path))
    json.dumps(d)
    assert d["files"] == ["flight.jsonl", "trajectory.png"] and d["ok"] is False
    assert d["checks"]["outcome"] == "landed" and d["mission_t"] == 4.5 and d["wall"].endswith("Z")


def test_bootloader_bogus_is_refused():
    out = subprocess.run(["make", "-s", "-C", str(FIRMWARE), "-n", "size", "BOOTLOADER=bogus"], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode != 0 and "BOOTLOADER=bogus: expected new" in out.stderr
    for value in ("new", "old"):
        ok = subprocess.run(["make", "-s", "-C", str(FIRMWARE), "-n", "size", f"BOOTLOADER={value}"],
                            capture_output=True, text=True, timeout=60)
        assert ok.returncode == 0, ok.stderr


def _fake_tool(tmp_path, body):
    tool = tmp_path / "gs"
    tool.write_text("#!/bin/sh\n" + body)
    tool.chmod(0o755)
    return tool


def test_flash_finds_the_port_with_groundstation_ports(simnano_build, tmp_path):
    from hilrig.nano import build  # noqa: F401  (simnano_build made firmware.hex)

    device = tmp_path / "ttyUSB7"
    device.write_text("")
    # the port finder's answer when exactly one adapter is plugged in
    tool = _fake_tool(tmp_path, f'[ "$*" = "-q ports --pick" ] && echo {device} && exit 0\nexit 3\n')
    out = subprocess.run(["make", "-s", "-C", str(FIRMWARE), "flash", f"GROUNDSTATION={tool}", "AVRDUDE=echo avrdude"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert f"flash: the USB-serial adapter is {device}" in out.stdout
    assert f"avrdude -p atmega328p -c arduino -P {device} -b 115200" in out.stdout
    # none or several: the finder's own listing (on its stderr), and make fails asking for PORT
    tool = _fake_tool(tmp_path, 'echo "groundstation ports: error: 2 likely XBee adapters ..." >&2; exit 1\n')
    out = subprocess.run(["make", "-s", "-C", str(FIRMWARE), "flash", f"GROUNDSTATION={tool}", "AVRDUDE=echo avrdude"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode != 0 and "2 likely XBee adapters" in out.stderr and "give PORT=" in out.stderr
    assert "avrdude -p" not in out.stdout


def test_ports_pick_is_what_flash_calls(monkeypatch, capsys):
    from groundstation import ports
    from groundstation.cli import main

    monkeypatch.setattr(ports, "_default_comports", lambda: [types.SimpleNamespace(
        device="/dev/ttyUSB3", vid=0x1A86, pid=0x7523, manufacturer="", product="", serial_number="",
        description="")])
    monkeypatch.setattr(ports.os, "access", lambda *a: True)
    assert main(["-q", "ports", "--pick"]) == 0
    assert capsys.readouterr().out == "/dev/ttyUSB3\n"


def test_make_ground_station_installs_only_the_ground_station():
    out = subprocess.run(["make", "-s", "-C", str(ROOT), "-n", "ground-station"], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    recipe = out.stdout
    assert "tools/ensure-apt.sh ground-station" in recipe
    assert "-c requirements.lock ./groundstation" in recipe
    assert "hil_tests" not in recipe and "-e " not in recipe and "firmware" not in recipe
    packages = subprocess.run(["bash", str(ROOT / "tools" / "ensure-apt.sh"), "--list", "ground-station"],
                              capture_output=True, text=True, timeout=60, env={**os.environ}).stdout.split()
    assert packages == ["python3", "python3-venv"]
    everything = subprocess.run(["bash", str(ROOT / "tools" / "ensure-apt.sh"), "--list"], capture_output=True,
                                text=True, timeout=60).stdout.split()
    assert {"clang", "libgtest-dev", "simavr"} <= set(everything)
    readme = (ROOT / "README.md").read_text()
    assert "make ground-station" in readme and "field laptop" in readme


def test_crc_benchmark_runs_and_agrees(capsys):
    from hilrig.bench.crc import main, table_crc16

    from groundstation.protocol import crc16

    assert table_crc16(b"123456789") == crc16(b"123456789") == 0x29B1
    assert main(["--repeat", "5", "--no-record"]) == 0
    out = capsys.readouterr().out
    assert "| 255 |" in out and "binascii.crc_hqx" in out
