"""``groundstation fly`` against the simulated drone: it refuses to take off when the preflight fails."""

from __future__ import annotations

from groundstation.cli import main


def test_fly_refuses_to_take_off_without_the_nano(tmp_path, capsys):
    from hilrig.ardrone import SimDrone
    from hilrig.ardrone.testing import free_address

    address = free_address()
    # loop:// is a serial port where nothing answers: a Nano switched off, or an XBee not paired
    with SimDrone(address=address, scenario="frontal-1") as drone:
        code = main(["fly", "--port", "loop://", "--address", address, "--yes", "--out", str(tmp_path / "f")])
        state = drone.state
    assert code == 1
    err = capsys.readouterr().err
    assert "refusing to take off: no message from the Nano (powered? XBee paired? right port?)" in err
    assert state.flight.name == "LANDED"
    assert not [e for e in drone.events if e["event"] == "takeoff"]
    assert (tmp_path / "f" / "flight.jsonl").is_file()


def test_demo_bad_scenario_is_one_line(capsys):
    from hilrig.demo import main as demo

    assert demo(["--scenario", "no-such-scenario", "--out", "/tmp/never-written"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("hilrig.demo: error:") and "no-such-scenario" in err


# --- hilrig-sim: the rig's own command (it was 'groundstation sim') ---------------------------------
import pytest  # noqa: E402


@pytest.mark.parametrize("argv,needle", [
    (["--max-seconds", "0"], "--max-seconds"),
    (["--max-seconds", "nan"], "--max-seconds"),
    (["--speed", "0"], "--speed"),
    (["--speed", "9"], "speed"),
    (["--latency-ms", "-5"], "latency_ms"),
    (["--scenario", "no-such-scenario"], "no-such-scenario"),
    (["--cruise-speed", "-1"], "cruise"),
    (["--detector", "nope"], "detector"),
])
def test_sim_refuses_a_bad_argument_before_printing_or_creating_anything(tmp_path, capsys, argv, needle):
    from hilrig.sim import main as sim

    out = tmp_path / "never"
    assert sim(argv + ["--out", str(out)]) == 1
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith("hilrig-sim: error:") and captured.err.count("\n") == 1, captured.err
    assert needle in captured.err
    assert not out.exists()


def test_sim_refuses_a_folder_that_holds_a_flight(tmp_path, capsys):
    from hilrig.sim import main as sim

    (tmp_path / "flight.jsonl").write_text('{"kind": "header"}\n')
    assert sim(["--out", str(tmp_path)]) == 1
    captured = capsys.readouterr()
    assert captured.out == "" and "already holds a flight" in captured.err
    assert not (tmp_path / "rig").exists()


def test_demo_refuses_max_seconds_zero_before_anything(tmp_path, capsys):
    from hilrig.demo import main as demo

    assert demo(["--max-seconds", "0", "--out", str(tmp_path / "d")]) == 1
    captured = capsys.readouterr()
    assert captured.out == "" and "max_seconds" in captured.err and not (tmp_path / "d").exists()


def test_the_sim_command_is_the_rigs_not_the_ground_stations(capsys):
    from groundstation.cli import main

    with pytest.raises(SystemExit):
        main(["sim"])
    assert "invalid choice: 'sim'" in capsys.readouterr().err
