"""The flight folder's figures and exports: time series from the log, CSV tables, MCAP read back."""

from __future__ import annotations

import csv
import json

import pytest

from groundstation.cli import main
from groundstation.mission.flightlog import FlightLog


def tiny_flight(folder):
    """A hand-made flight log with exact numbers: 3.5 s, 2 valid DISTANCEs and one invalid, one TRIGGER."""
    log = FlightLog(folder)
    log.write("header", None, config={"goal_m": 4.0}, vision={},
              world={"start": [1.0, 0.0], "goal_x": 5.0, "boxes": [{"lo": [3.0, -0.4], "hi": [3.5, 0.4],
                                                                    "role": "frontal"}]})
    log.write("in", -0.5, event="NanoMessage", message={"name": "CONFIG", "time_ms": 0, "threshold1_cm": 160,
                                                        "threshold2_cm": 140, "threshold3_cm": 125})
    log.write("log", 0.0, what="state", text="PREFLIGHT -> TAKEOFF", data={"from": "PREFLIGHT", "to": "TAKEOFF",
                                                                          "why": "ok", "x": 0.0, "y": 0.0})
    log.write("in", 0.0, event="NavSample", sequence=1, control="LANDED", battery_pct=90.0, altitude_m=0.0,
              vx=0.0, vy=0.0, psi_deg=10.0)
    log.write("in", 0.5, event="NanoMessage", message={"name": "DISTANCE", "time_ms": 500, "distance_cm": 0,
                                                       "raw_cm": 0, "signal": 0, "flags": 2})
    log.write("log", 1.0, what="state", text="TAKEOFF -> CRUISE", data={"from": "TAKEOFF", "to": "CRUISE",
                                                                       "why": "airborne", "x": 0.0, "y": 0.0})
    log.write("in", 1.0, event="NavSample", sequence=2, control="FLYING", battery_pct=90.0, altitude_m=1.0,
              vx=0.5, vy=-0.2, psi_deg=10.0)
    log.write("in", 1.5, event="NanoMessage", message={"name": "DISTANCE", "time_ms": 1500, "distance_cm": 170,
                                                       "raw_cm": 171, "signal": 90, "flags": 1})
    log.write("in", 1.5, event="NavSample", sequence=3, control="FLYING", battery_pct=90.0, altitude_m=1.0,
              vx=0.5, vy=-0.2, psi_deg=10.0)   # navdata gaps over 0.5 s are not integrated: a sample each 0.5 s
    log.write("truth", 1.5, pose={"x": 1.7, "y": 0.1, "z": 1.0, "lidar_m": 1.7})
    log.write("log", 2.0, what="trigger", text="TRIGGER 1", data={"index": 1, "time_ms": 2000, "measured_cm": 160,
                                                                 "threshold_cm": 160, "x": 0.5, "y": 0.2, "cycle": 1})
    log.write("in", 2.0, event="NanoMessage", message={"name": "DISTANCE", "time_ms": 2000, "distance_cm": 160,
                                                       "raw_cm": 160, "signal": 95, "flags": 1})
    log.write("in", 2.0, event="NavSample", sequence=4, control="FLYING", battery_pct=89.0, altitude_m=1.0,
              vx=0.5, vy=-0.2, psi_deg=10.0)
    log.write("truth", 2.0, pose={"x": 2.0, "y": 0.2, "z": 1.0, "lidar_m": 1.6})
    log.write("out", 2.0, action="DroneCommand", command="hover", roll=0.0, pitch=0.0)
    log.write("log", 3.0, what="state", text="CRUISE -> LAND", data={"from": "CRUISE", "to": "LAND",
                                                                    "why": "done", "x": 0.5, "y": 0.2})
    log.write("summary", 3.0, outcome="landed", success=True, reason="test")
    log.close()
    return folder


def test_series_from_the_log_are_exact(tmp_path):
    from groundstation.mission.export import load_series

    s = load_series(tiny_flight(tmp_path))
    assert s.distance.tolist() == [[1.5, 170.0], [2.0, 160.0]]           # the invalid reading left out
    assert s.thresholds == (160, 140, 125)                                # the Nano's CONFIG, not the defaults
    assert s.triggers == [(2.0, 1, 160.0)]
    assert s.states == [(-0.5, "PREFLIGHT"), (0.0, "TAKEOFF"), (1.0, "CRUISE"), (3.0, "LAND")]
    # dead reckoning as the mission does it: 0.5 m/s forward, 0.2 m/s right (y is left) for 1 s
    t, x, y, state = s.path[-1]
    assert (t, state) == (2.0, "CRUISE") and x == pytest.approx(0.5) and y == pytest.approx(0.2)
    assert s.velocity[-1].tolist() == pytest.approx([2.0, 0.5, 0.2])
    assert s.truth == [(1.5, 1.7, 0.1), (2.0, 2.0, 0.2)] and s.end_t == 3.0


def test_timeseries_figure_has_distance_thresholds_triggers_speeds_and_state_band(tmp_path):
    from groundstation.mission.export import load_series
    from groundstation.mission.pictures import timeseries, timeseries_figure

    series = load_series(tiny_flight(tmp_path))
    fig = timeseries_figure(series)
    ax_d, ax_v, ax_s = fig.axes[:3]
    thresholds = sorted(line.get_ydata()[0] for line in ax_d.get_lines() if line.get_linestyle() == "--")
    assert thresholds == [125, 140, 160]
    assert [t.get_text() for t in ax_d.get_legend().get_texts()] == [
        "LIDAR distance (filtered)", "trigger thresholds 160 / 140 / 125 cm", "TRIGGER"]
    assert [t.get_text() for t in ax_v.get_legend().get_texts()] == ["forward (x)", "sideways (y, left +)"]
    assert ax_d.get_ylabel() == "distance ahead (cm)" and ax_v.get_ylabel() == "speed (m/s)"
    assert ax_s.get_xlabel() == "mission time (s)"
    assert [t.get_text() for t in ax_s.get_legend().get_texts()] == ["PREFLIGHT", "TAKEOFF", "CRUISE", "LAND"]
    out = timeseries(tmp_path / "ts.png", series)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_trajectory_has_metre_axes_a_legend_with_the_start_and_the_estimate_over_the_truth(tmp_path):
    from groundstation.mission.export import load_series
    from groundstation.mission.pictures import trajectory_figure

    s = load_series(tiny_flight(tmp_path))
    fig = trajectory_figure(s.path, truth=s.truth, world=s.world, events=s.events)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "x, forward (m)" and ax.get_ylabel() == "y, left (m)"
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    for name in ("take-off point", "estimated path (navdata)", "true path (simulator)", "obstacle (frontal)",
                 "goal line", "TRIGGER (where the drone was)"):
        assert name in labels, labels
    lines = {line.get_label(): line for line in ax.get_lines()}
    assert lines["estimated path (navdata)"].get_zorder() > lines["true path (simulator)"].get_zorder()
    assert lines["estimated path (navdata)"].get_xdata().tolist()[-1] == pytest.approx(1.5)   # start x 1.0 + 0.5
    fig.canvas.draw()
    ticks = [t.get_text().replace("\N{MINUS SIGN}", "-") for t in ax.get_xticklabels() if t.get_text()]
    assert ticks and all(float(v) == float(v) for v in ticks)   # numbers: the axes are in metres


def test_replay_export_csv_writes_the_tables(tmp_path, capsys):
    folder = tiny_flight(tmp_path / "f")
    assert main(["replay", str(folder), "--export", "csv"]) == 0
    assert "wrote" in capsys.readouterr().out
    with open(folder / "csv" / "distance.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [(r["t"], r["distance_cm"], r["valid"]) for r in rows] == [("0.5", "0", "0"), ("1.5", "170", "1"),
                                                                      ("2.0", "160", "1")]
    with open(folder / "csv" / "navdata.csv", newline="") as f:
        nav = list(csv.DictReader(f))
    assert float(nav[-1]["x_m"]) == pytest.approx(0.5) and nav[-1]["control"] == "FLYING"
    with open(folder / "csv" / "triggers.csv", newline="") as f:
        assert list(csv.DictReader(f))[0]["measured_cm"] == "160"
    names = sorted(p.name for p in (folder / "csv").iterdir())
    assert names == ["commands.csv", "distance.csv", "events.csv", "nano.csv", "navdata.csv", "states.csv",
                     "triggers.csv", "truth.csv"]


def test_replay_export_mcap_reads_back_with_the_mcap_reader(tmp_path, capsys):
    from mcap.reader import make_reader

    folder = tiny_flight(tmp_path / "f")
    assert main(["replay", str(folder), "--export", "mcap", "--to", str(tmp_path / "x.mcap"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["written"] == [str(tmp_path / "x.mcap")]
    with open(tmp_path / "x.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        assert all(c.message_encoding == "json" for c in topics.values())
        assert {s.encoding for s in summary.schemas.values()} == {"jsonschema"}
        messages = [(channel.topic, message.log_time, json.loads(message.data))
                    for _, channel, message in reader.iter_messages(log_time_order=True)]
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert {"/nano/distance", "/nano/config", "/drone/navdata", "/mission/pose", "/mission/state", "/mission/log",
            "/mission/command", "/sim/truth"} <= set(topics)
    distances = [m for topic, _, m in messages if topic == "/nano/distance"]
    assert [d["distance_cm"] for d in distances] == [0, 170, 160]
    states = [m["to"] for topic, _, m in messages if topic == "/mission/state"]
    assert states == ["TAKEOFF", "CRUISE", "LAND"]
    times = [t for _, t, _ in messages]
    assert times == sorted(times) and times[-1] - times[0] == pytest.approx(3.5e9, abs=1e6)
    assert "flight" in metadata and json.loads(metadata["flight"]["config"]) == {"goal_m": 4.0}


def test_replay_pictures_and_json(tmp_path, capsys):
    import sys

    sys.path.insert(0, __file__.rsplit("/", 1)[0])
    from test_mission_machine import Script
    from test_mission_replay import logged

    folder = tiny_flight(tmp_path / "f")
    assert main(["replay", str(folder), "--pictures"]) == 0
    assert (folder / "trajectory.png").is_file() and (folder / "timeseries.png").is_file()
    capsys.readouterr()
    script = Script()
    log = logged(tmp_path / "g", script)
    script.boot_and_fly()
    script.run(1.0)
    script.link_up = False          # link lost in the cruise: hover, land
    script.until_state(script.m.state.DONE, 10)
    log.close()
    assert main(["replay", str(tmp_path / "g"), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["ok"] and report["same_flight"] and report["replayed_states"][:1] == ["TAKEOFF"]
    assert report["wall"].endswith("Z") and "mission_t" in report


def test_export_errors_are_one_line(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "none"), "--export", "csv"]) == 1
    assert "not a flight folder" in capsys.readouterr().err
    folder = tiny_flight(tmp_path / "f")
    assert main(["replay", str(folder), "--to", "x"]) == 1
    assert "--to: only with --export" in capsys.readouterr().err
    (tmp_path / "file").write_text("")
    assert main(["replay", str(folder), "--export", "csv", "--to", str(tmp_path / "file" / "sub")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot create the folder" in err[0]


def test_every_mission_state_has_a_band_colour():
    from groundstation.mission.pictures import STATE_COLOURS, state_colour
    from groundstation.mission.table import State

    for state in State:
        assert state_colour(state.value) in STATE_COLOURS.values(), state
    assert state_colour("BRAKE_FOR_GOAL") == STATE_COLOURS["BRAKE"] and state_colour("NEW_THING") == "#cccccc"


def test_mcap_log_time_is_the_wall_clock_of_the_header(tmp_path):
    from mcap.reader import make_reader

    from groundstation.mission.export import export_mcap

    folder = tmp_path / "f"
    log = FlightLog(folder)
    log.write("header", None, config={}, vision={}, wall_at_start_s=1_700_000_000.0)
    log.write("log", 2.5, what="state", text="x", data={"from": "PREFLIGHT", "to": "TAKEOFF", "why": "ok"})
    log.close()
    with open(export_mcap(folder), "rb") as f:
        times = [m.log_time for _, _, m in make_reader(f).iter_messages()]
    assert times == [1_700_000_002_500_000_000] * 2      # /mission/state and /mission/log, 2.5 s after the start


@pytest.mark.parametrize("record, message", [
    ({"t": 1.0, "kind": "in", "event": "NanoMessage", "message": [1, 2]}, "message is not an object"),
    ({"t": "soon", "kind": "log", "what": "state", "data": {}}, "t 'soon' is not a number of seconds"),
    ({"t": 1.0, "kind": "truth", "pose": 3}, "pose is not an object"),
])
def test_a_damaged_record_is_one_line_for_every_export(tmp_path, capsys, record, message):
    folder = tiny_flight(tmp_path / "f")
    with open(folder / "flight.jsonl", "a", encoding="utf-8") as f:
        f.write(json.dumps(record) + "\n")
    for argv in (["--export", "csv"], ["--export", "mcap"], ["--pictures"]):
        assert main(["replay", str(folder), *argv]) == 1, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0] and "record 18" in err[0], (argv, err)
    assert not (folder / "flight.mcap").exists()


def test_every_flight_log_header_holds_the_wall_clock_of_its_start(tmp_path):
    import time

    from groundstation.mission.flightlog import read_log

    before = time.time()
    header = read_log(tiny_flight(tmp_path / "f"))[0]
    assert before - 1 <= header["wall_at_start_s"] <= time.time() and header["wall_at_start"].endswith("Z")
