"""The TOML configuration file: keys derived from the code, profiles, precedence, one-line errors."""

from __future__ import annotations

import dataclasses
import json
import tomllib

import pytest

from groundstation import settings as st
from groundstation.cli import main
from groundstation.mission.config import MissionConfig


@pytest.fixture(autouse=True)
def no_user_config(tmp_path, monkeypatch):
    """Never read the real ~/.config of whoever runs the tests."""
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "xdg"))
    monkeypatch.delenv(st.ENV_VAR, raising=False)


def write(path, text):
    path.write_text(text, encoding="utf-8")
    return path


def test_every_mission_field_and_analyzer_parameter_is_a_key():
    import inspect

    from groundstation.vision import Analyzer

    keys = st.schema()
    assert set(keys["mission"]) == {f.name for f in dataclasses.fields(MissionConfig)}
    params = {p.name for p in inspect.signature(Analyzer.__init__).parameters.values()
              if p.kind is p.KEYWORD_ONLY and isinstance(p.default, (bool, int, float, str))}
    assert set(keys["vision"]) | set(st.CAMERA_IN_VISION) == params
    assert {"hfov_deg", "template", "video_latency_ms"} <= set(keys["camera"])
    assert set(keys["link"]) == {"port"} and "address" in keys["drone"]


def test_a_field_added_to_the_dataclass_appears_in_the_file_with_its_comment(monkeypatch):
    @dataclasses.dataclass(frozen=True)
    class Extended(MissionConfig):
        wind_limit_m_s: float = 3.0     # above this wind, do not take off

    import groundstation.mission.config as config

    monkeypatch.setattr(config, "MissionConfig", Extended)
    assert st.schema()["mission"]["wind_limit_m_s"].doc == "above this wind, do not take off"
    assert "# above this wind, do not take off\n# wind_limit_m_s = 3.0" in st.default_text()


def test_init_writes_a_commented_file_that_parses_to_the_defaults(tmp_path, capsys):
    path = tmp_path / "gs" / "config.toml"
    assert main(["config-file", "--init", "--config", str(path)]) == 0
    text = path.read_text()
    assert tomllib.loads(text) == {s: {} for s in st.SECTION_HELP}   # every key commented out
    assert "# no HEALTH/DISTANCE for this long: link lost (DISTANCE is 10 Hz)\n# link_timeout_s = 1.5" in text
    assert "# cruise_speed = 0.3" in text and '# detector = "sift"' in text and "# video_latency_ms = 400.0" in text
    # uncommenting a line is all it takes
    write(path, text.replace("# cruise_speed = 0.3", "cruise_speed = 0.25"))
    assert st.load(path).mission_config().cruise_speed == 0.25
    assert main(["config-file", "--init", "--config", str(path)]) == 1      # never over an existing file
    assert "already exists" in capsys.readouterr().err


def test_default_path_and_environment(tmp_path, monkeypatch):
    assert st.default_path() == tmp_path / "xdg" / "groundstation" / "config.toml"
    assert st.load().path is None                                           # missing default: the defaults
    write(tmp_path / "mine.toml", "[drone]\naddress = '192.168.1.7'\n")
    monkeypatch.setenv(st.ENV_VAR, str(tmp_path / "mine.toml"))
    assert st.load().get("drone", "address") == "192.168.1.7"


def test_profiles_and_precedence(tmp_path, capsys):
    path = write(tmp_path / "c.toml", """
[mission]
cruise_speed = 0.25
[camera]
video_latency_ms = 420
[profile.bench.camera]
video_latency_ms = 380.0
[profile.bench.mission]
goal_m = 5
""")
    base = st.load(path)
    assert base.get("camera", "video_latency_ms") == 420.0 and base.get("mission", "goal_m") == 8.0
    bench = st.load(path, profile="bench")
    assert bench.get("camera", "video_latency_ms") == 380.0 and bench.get("mission", "goal_m") == 5.0
    assert bench.get("mission", "cruise_speed") == 0.25                      # the sections still apply
    assert bench.origin_of("mission", "goal_m") == f"{path} [profile.bench]"
    st.apply_overrides(bench, ["mission.goal_m=6.5", "mission.return_to_line=false"])
    cfg = bench.mission_config()
    assert (cfg.goal_m, cfg.return_to_line) == (6.5, False)
    assert main(["config-file", "--config", str(path), "--profile", "bench", "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["profile"] == "bench" and shown["settings"]["camera"]["video_latency_ms"] == 380.0


@pytest.mark.parametrize("text, profile, message", [
    ("[mission]\ncruse_speed = 0.2\n", None,
     "c.toml: [mission] unknown key 'cruse_speed' (did you mean 'cruise_speed'?)"),
    ("[mission]\ncruise_speed = 3.0\n", None, "c.toml: [mission] cruise_speed: 3.0 is outside [0.05, 2.0]"),
    ("[mission]\ncruise_speed = 'fast'\n", None, "c.toml: [mission] cruise_speed: 'fast' must be a number"),
    ("[mission]\nsafety_limit = 2.5\n", None, "c.toml: [mission] safety_limit: 2.5 must be an integer"),
    ("[mission]\nreturn_to_line = 1\n", None, "c.toml: [mission] return_to_line: 1 must be true or false"),
    ("[camera]\nhfov_deg = 300\n", None, "c.toml: [camera] hfov_deg: 300.0 is outside [1.0, 179.0]"),
    ("[vision]\ndetector = 'nope'\n", None, "c.toml: [vision] detector: 'nope' is not one of sift, surf, orb, akaze"),
    ("[wheels]\nn = 4\n", None, "c.toml: unknown section [wheels]"),
    ("[camera]\ncalibration = 'nowhere.json'\n", None,
     "c.toml: [camera] calibration: nowhere.json: no such camera file"),
    ("[mission\n", None, "c.toml: not TOML: "),
    ("[profile.a.mission]\ngoal_m = 0.1\n", None, "c.toml [profile.a]: [mission] goal_m: 0.1 is outside"),
    ("[profile.a.mission]\ngoal_m = 5\n", "b", "c.toml: no [profile.b] (profiles: a)"),
])
def test_bad_files_are_one_line_naming_the_file_the_key_and_the_rule(tmp_path, capsys, text, profile, message):
    path = write(tmp_path / "c.toml", text)
    argv = ["config-file", "--config", str(path)] + (["--profile", profile] if profile else [])
    assert main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


def test_missing_explicit_file_and_bad_set(tmp_path, capsys):
    assert main(["config-file", "--config", str(tmp_path / "none.toml")]) == 1
    assert "no such configuration file (write one: groundstation config-file --init)" in capsys.readouterr().err
    for assignment, message in (("mission.cruise_speed", "not SECTION.KEY=VALUE"),
                                ("mission.nope=1", "[mission] has no key 'nope'"),
                                ("mission.cruise_speed=fast", "--set mission.cruise_speed: 'fast' must be a number")):
        assert main(["config-file", "--set", assignment]) == 1
        assert message in capsys.readouterr().err


def test_the_command_line_overrides_the_file_in_fly(tmp_path, capsys):
    from groundstation.commands.fly import _config, _settings
    from groundstation.cli import build_parser

    path = write(tmp_path / "c.toml", "[mission]\ncruise_speed = 0.25\nmin_confidence = 0.5\n[camera]\nhfov_deg = 70\n"
                                      "[link]\nport = 'loop://'\n")
    args = build_parser().parse_args(["fly", "--config", str(path), "--cruise-speed", "0.2", "--keep-offset"])
    settings = _settings(args)
    cfg = _config(args, settings)
    assert (cfg.cruise_speed, cfg.min_confidence, cfg.return_to_line) == (0.2, 0.5, False)
    assert settings.vision_options()["hfov_deg"] == 70.0 and settings.get("link", "port") == "loop://"
    # a bad value from the command line is named by its option, from --set by the key
    assert main(["fly", "--config", str(path), "--min-confidence", "2", "--yes"]) == 1
    assert "--min-confidence: 2.0 is outside [0.0, 1.0]" in capsys.readouterr().err
    assert main(["fly", "--config", str(path), "--set", "mission.max_tilt=3", "--yes"]) == 1
    assert "--set mission.max_tilt: 3.0 is outside" in capsys.readouterr().err


def test_the_camera_calibration_file_of_the_configuration_reaches_the_analyzer(tmp_path):
    from groundstation.settings import check_vision, load
    from groundstation.vision import Analyzer, save_camera
    from groundstation.vision.camera import ardrone2_camera

    cam = tmp_path / "camera.json"
    save_camera(ardrone2_camera(640, 360), cam)
    path = write(tmp_path / "c.toml", f"[camera]\ncalibration = '{cam}'\n")
    settings = load(path)
    check_vision(settings)
    options = settings.vision_options()
    assert options["camera"] == str(cam)
    a = Analyzer(**options)
    assert a.camera.fx == pytest.approx(ardrone2_camera(640, 360).fx)
    assert load(write(tmp_path / "d.toml", "")).vision_options()["camera"] == "pinhole"
