"""Logging (-v/-q on every command, two clocks a line) and the consistency of the command line."""

from __future__ import annotations

import argparse
import io
import logging
import re

import pytest

from groundstation import logsetup
from groundstation.cli import build_parser, in_option_words, main


def all_parsers(parser, path=("groundstation",)):
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, child in action.choices.items():
                yield from all_parsers(child, path + (name,))


def test_every_command_has_v_and_q_and_a_help_on_every_option():
    found = list(all_parsers(build_parser()))
    assert len(found) > 14
    names = {" ".join(path) for path, _ in found}
    assert {"groundstation ports", "groundstation config-file", "groundstation listen", "groundstation replay",
            "groundstation drone status"} <= names
    for path, parser in found:
        options = {o for a in parser._actions for o in a.option_strings}
        assert {"-v", "--verbose", "-q", "--quiet"} <= options, path
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction) or action.help == argparse.SUPPRESS:
                continue
            assert action.help, (path, action.dest)     # e.g. the port of ping, config and mode
            # one spelling: options are --kebab-case words
            for o in action.option_strings:
                assert re.fullmatch(r"-[a-z]|--[a-z0-9]+(-[a-z0-9]+)*", o), (path, o)


def test_the_port_is_an_option_everywhere_and_detector_a_choice():
    found = dict(all_parsers(build_parser()))
    for name in ("listen", "ping", "config", "mode", "fly"):
        options = {o for a in found[("groundstation", name)]._actions for o in a.option_strings}
        assert "--port" in options, name
    for name in ("fly", "analyze", "calibrate"):
        detector = [a for a in found[("groundstation", name)]._actions if "--detector" in a.option_strings][0]
        assert tuple(detector.choices) == ("sift", "surf", "orb", "akaze"), name
    # the rig's hilrig-sim takes fly's mission options: the same choice there
    from hilrig.sim import build_parser as sim_parser

    detector = [a for a in sim_parser()._actions if "--detector" in a.option_strings][0]
    assert tuple(detector.choices) == ("sift", "surf", "orb", "akaze")


def test_levels_of_v_and_q():
    assert logsetup.level_for() == logging.WARNING
    assert logsetup.level_for(1) == logging.INFO and logsetup.level_for(2) == logsetup.level_for(5) == logging.DEBUG
    assert logsetup.level_for(0, 1) == logging.ERROR and logsetup.level_for(0, 3) == logging.CRITICAL
    args = build_parser().parse_args(["-v", "listen", "-vv"])
    assert args.verbose == 2        # the subcommand's count; a -v before the name alone is kept too
    assert build_parser().parse_args(["-v", "listen"]).verbose == 1


def test_a_log_line_carries_the_wall_clock_and_the_mission_time():
    stream = io.StringIO()
    logsetup.configure(1, 0, stream=stream)
    log = logging.getLogger("groundstation.test")
    log.info("before the mission")
    log.info("TRIGGER 1", extra={"mission_t": 12.3456})
    logsetup.set_mission_clock(lambda: 3.5)
    try:
        log.info("from the clock")
        log.debug("hidden at -v")
    finally:
        logsetup.set_mission_clock(None)
    lines = stream.getvalue().splitlines()
    stamp = r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3}Z"
    assert re.fullmatch(stamp + r" {14}INFO     groundstation\.test: before the mission", lines[0]), lines[0]
    assert re.fullmatch(stamp + r"  m\+  12\.346  INFO     groundstation\.test: TRIGGER 1", lines[1]), lines[1]
    assert "m+   3.500" in lines[2] and len(lines) == 3
    logsetup.configure(0, 1, stream=stream)       # configure again: one handler, not two
    assert len([h for h in logging.getLogger("groundstation").handlers if getattr(h, "_groundstation_handler", 0)]) == 1
    logsetup.configure()


def test_stamps_for_json_outputs():
    s = logsetup.stamps(1.23456, wall_s=0.0)
    assert s == {"wall": "1970-01-01T00:00:00.000Z", "mission_t": 1.235}
    assert logsetup.stamps()["mission_t"] is None
    import time

    assert abs(logsetup.wall_from_monotonic(time.monotonic()) - time.time()) < 0.5


def test_message_json_has_wall_and_mission_time():
    import json
    import time

    from groundstation.commands.link import message_json
    from groundstation.link import Received
    from groundstation.protocol import Distance, DistFlag

    item = Received(Distance(time_ms=5, distance_cm=150, raw_cm=151, signal=80, flags=DistFlag.VALID), time.monotonic())
    d = json.loads(message_json(item))
    assert d["type"] == "DISTANCE" and d["distance_cm"] == 150 and "arrival" in d
    assert d["wall"].endswith("Z") and d["mission_t"] is None


@pytest.mark.parametrize("message, command, expected", [
    ("hfov_deg: 500.0 is outside [1.0, 179.0]", "analyze", "--hfov: 500.0 is outside [1.0, 179.0]"),
    ("goal_m: 0.1 is outside [0.5, 1000.0]", "fly", "--goal-m: 0.1 is outside [0.5, 1000.0]"),
    ("latency_ms: -1 is outside", "fly", "--latency-ms: -1 is outside"),
    ("video_latency: -1 is outside", "fly", "--latency-ms: -1 is outside"),
    ("at: the distance 'x' is not a number of cm", "calibrate", "--at: the distance 'x' is not a number of cm"),
    ("cannot open x: y", "fly", "cannot open x: y"),            # not a parameter: left alone
    ("unknown_thing: z", "fly", "unknown_thing: z"),
])
def test_errors_name_the_option_not_the_python_parameter(message, command, expected):
    parser = dict(all_parsers(build_parser()))[("groundstation", command)]
    assert in_option_words(message, parser) == expected


def test_option_words_end_to_end(capsys):
    from pathlib import Path

    frames = [str(Path(__file__).parent / "data" / "vision" / f"frontal4_{i}.png") for i in (1, 2, 3)]
    assert main(["analyze", *frames, "--hfov", "500"]) == 1
    assert capsys.readouterr().err.strip() == "groundstation analyze: error: --hfov: 500.0 is outside [1.0, 179.0]"
    assert main(["fly", "--goal-m", "0.1", "--port", "loop://", "--yes"]) == 1
    assert capsys.readouterr().err.strip() == "groundstation fly: error: --goal-m: 0.1 is outside [0.5, 1000.0]"
    assert main(["fly", "--latency-ms", "-5", "--port", "loop://", "--yes"]) == 1
    assert "--latency-ms: -5.0 is outside" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["fly", "--detector", "nope"])
    assert exc.value.code == 2 and "invalid choice: 'nope'" in capsys.readouterr().err


def test_help_reads_consistently(capsys):
    for argv in (["--help"], ["listen", "--help"], ["ports", "--help"], ["config-file", "--help"],
                 ["replay", "--help"], ["fly", "--help"]):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "ports" in out and "config-file" in out and "-v, --verbose" in out and "--port PORT" in out
