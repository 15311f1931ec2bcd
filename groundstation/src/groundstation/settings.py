"""The configuration file: every mission, vision, camera, link and drone setting in one TOML file.

Default path: ``$GROUNDSTATION_CONFIG``, else ``$XDG_CONFIG_HOME/groundstation/config.toml``
(``~/.config/groundstation/config.toml``); ``--config FILE`` names another one. A missing default
file is not an error (the built-in defaults apply); a missing ``--config FILE`` is.

Layout (``groundstation config-file --init`` writes it with every key commented)::

    [mission]                  # groundstation.mission.MissionConfig, one key per field
    cruise_speed = 0.3
    [vision]                   # groundstation.vision.Analyzer's keyword parameters
    detector = "sift"
    [camera]                   # the drone's camera: field of view, template, video latency
    video_latency_ms = 400.0
    [link]                     # the XBee adapter
    port = "/dev/ttyUSB0"
    [drone]
    address = "192.168.1.1"

    [profile.bench-drone.camera]   # per drone: overrides the sections above with --profile bench-drone
    video_latency_ms = 380.0

The keys are derived from the code (the dataclasses' fields, the analyzer's signature): a setting
added there appears here, in ``--init``'s file and in the checks, without a change to this module.
Precedence: built-in defaults < the file's sections < the chosen profile < the command line.

An unknown key or a bad value is one :class:`ConfigFileError` line naming the file, the key and the
rule, e.g. ``config.toml: [mission] cruise_speed: 3.0 is outside [0.05, 1.0]``.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import logging
import math
import os
import pathlib
import textwrap
import tomllib
from typing import Any

from .errors import GroundStationError

ENV_VAR = "GROUNDSTATION_CONFIG"
log = logging.getLogger(__name__)


class ConfigFileError(GroundStationError):
    """The configuration file is unreadable, not TOML, or holds an unknown key or a bad value."""


# --- sections that are not someone else's dataclass ---------------------------------------------
@dataclasses.dataclass(frozen=True)
class CameraSettings:
    """The drone's front camera as the vision and the frame selection see it."""

    hfov_deg: float = 62.0             # horizontal field of view, degrees (AR.Drone 2.0 front camera)
    # reference distance-ratio template: geometric, table3, or a FILE.json from `groundstation calibrate`
    template: str = "geometric"
    # lens model keypoints are undistorted with: pinhole (ideal, of hfov_deg), ardrone2 (the published
    # AR.Drone 2.0 calibration) or a CAMERA.json from `groundstation calibrate-camera`
    calibration: str = "pinhole"
    video_latency_ms: float = 400.0    # capture to arrival of a frame, ms (measure it: docs/drone.md)


@dataclasses.dataclass(frozen=True)
class LinkSettings:
    """The serial link to the Nano (the XBee adapter)."""

    port: str = ""                     # serial port; empty: the one XBee-like adapter `groundstation ports` finds
    # (the serial speed is the firmware's and the protocol's, 57600: not a setting)


@dataclasses.dataclass(frozen=True)
class DroneSettings:
    """The AR.Drone 2.0 on its Wi-Fi."""

    address: str = "192.168.1.1"       # the drone's IP address (its own access point)


# --- the schema -------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Key:
    """One setting: its section, name, default value and the comment ``--init`` writes above it."""

    section: str
    name: str
    default: Any
    doc: str


def _field_comments(cls) -> dict[str, str]:
    """The comments of a dataclass's fields in its source: the trailing one and the block above."""
    try:
        lines, _ = inspect.getsourcelines(cls)
    except (OSError, TypeError):
        return {}
    tree = ast.parse(textwrap.dedent("".join(lines)))
    body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
    comments = {}
    for node in body:
        if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
            continue
        i = node.lineno - 1
        parts = []
        j = i - 1
        while j >= 0 and lines[j].strip().startswith("#"):
            parts.insert(0, lines[j].strip().lstrip("#").strip())
            j -= 1
        line = lines[i]
        if "#" in line:
            parts.append(line.split("#", 1)[1].strip())
        comments[node.target.id] = " ".join(p for p in parts if p)
    return comments


def _dataclass_keys(section: str, cls) -> list[Key]:
    docs = _field_comments(cls)
    keys = []
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            continue
        keys.append(Key(section, f.name, default, docs.get(f.name, "")))
    return keys


def _numpydoc_parameters(doc: str) -> dict[str, str]:
    """``{name: description}`` of a numpydoc ``Parameters`` section (``a, b : int`` lines too)."""
    out, names, lines = {}, [], inspect.cleandoc(doc or "").splitlines()
    try:
        start = lines.index("Parameters") + 2
    except ValueError:
        return out
    for line in lines[start:]:
        if line and not line.startswith(" "):
            if ":" not in line:   # the next section ("Examples")
                break
            names = [n.strip() for n in line.split(":")[0].split(",")]
            kind = line.split(":", 1)[1].strip() if ":" in line else ""
            for n in names:
                out[n] = f"({kind})" if kind else ""
        elif line.strip() and names:
            for n in names:
                out[n] = (out[n] + " " + line.strip()).strip()
    return out


CAMERA_IN_VISION = ("hfov_deg", "template")   # Analyzer parameters that belong to the camera
# [camera] keys passed to the Analyzer under another name.
CAMERA_TO_VISION = {"calibration": "camera"}


def _vision_keys() -> list[Key]:
    from .vision import Analyzer

    docs = _numpydoc_parameters(Analyzer.__doc__)
    keys = []
    for p in inspect.signature(Analyzer.__init__).parameters.values():
        if p.kind is not p.KEYWORD_ONLY or p.default is p.empty or p.name in CAMERA_IN_VISION:
            continue
        if not isinstance(p.default, (bool, int, float, str)):
            continue
        keys.append(Key("vision", p.name, p.default, docs.get(p.name, "")))
    return keys


SECTION_HELP = {
    "mission": "the mission's settings (metres, seconds, m/s): groundstation.mission.MissionConfig",
    "vision": "the vision's settings: groundstation.vision.Analyzer",
    "camera": "the drone's camera",
    "link": "the serial link to the Nano (XBee adapter)",
    "drone": "the AR.Drone 2.0",
}


def schema() -> dict[str, dict[str, Key]]:
    """Every setting by section and name, derived from the code (see the module's docstring)."""
    from .mission.config import MissionConfig

    keys = (_dataclass_keys("mission", MissionConfig) + _vision_keys()
            + _dataclass_keys("camera", CameraSettings) + _dataclass_keys("link", LinkSettings)
            + _dataclass_keys("drone", DroneSettings))
    out: dict[str, dict[str, Key]] = {s: {} for s in SECTION_HELP}
    for k in keys:
        out[k.section][k.name] = k
    return out


# --- the default path -------------------------------------------------------------------------
def default_path() -> pathlib.Path:
    """``$GROUNDSTATION_CONFIG``, else ``$XDG_CONFIG_HOME/groundstation/config.toml``."""
    if os.environ.get(ENV_VAR):
        return pathlib.Path(os.environ[ENV_VAR]).expanduser()
    base = os.environ.get("XDG_CONFIG_HOME") or os.path.join(os.path.expanduser("~"), ".config")
    return pathlib.Path(base) / "groundstation" / "config.toml"


# --- checking values --------------------------------------------------------------------------
def _type_rule(default) -> str:
    if isinstance(default, bool):
        return "must be true or false"
    if isinstance(default, int):
        return "must be an integer"
    if isinstance(default, float):
        return "must be a number"
    return "must be a string"


def coerce(key: Key, value):
    """``value`` in the type of ``key``'s default (an integer is a fine float), or ``ValueError``."""
    d = key.default
    ok = (isinstance(value, bool) if isinstance(d, bool) else
          isinstance(value, int) and not isinstance(value, bool) if isinstance(d, int) else
          isinstance(value, (int, float)) and not isinstance(value, bool) if isinstance(d, float) else
          isinstance(value, str))
    if not ok:
        raise ValueError(f"{value!r} {_type_rule(d)}")
    if isinstance(d, float):
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f"{value!r} must be a finite number")
    return value


def parse_text_value(key: Key, text: str):
    """A command line's ``--set SECTION.KEY=TEXT`` value in ``key``'s type."""
    d = key.default
    if isinstance(d, bool):
        if text.lower() in ("true", "yes", "1", "on"):
            return True
        if text.lower() in ("false", "no", "0", "off"):
            return False
        raise ValueError(f"{text!r} must be true or false")
    if isinstance(d, (int, float)):
        try:
            return coerce(key, int(text) if isinstance(d, int) else float(text))
        except ValueError:
            raise ValueError(f"{text!r} {_type_rule(d)}") from None
    return text


# --- the settings -----------------------------------------------------------------------------
@dataclasses.dataclass
class Settings:
    """The merged settings: a value per section and key, and where each came from."""

    values: dict[str, dict[str, Any]]
    source: dict[tuple[str, str], str]
    path: pathlib.Path | None = None
    profile: str | None = None

    def get(self, section: str, name: str):
        return self.values[section][name]

    def set(self, section: str, name: str, value, origin: str) -> None:
        self.values[section][name] = value
        self.source[(section, name)] = origin

    def mission_config(self):
        """The :class:`MissionConfig` of these settings (validated: ``ValueError`` names the key)."""
        from .mission.config import MissionConfig

        return MissionConfig(**self.values["mission"]).validate()

    def vision_options(self) -> dict:
        """Keyword arguments for :class:`groundstation.vision.Analyzer` (camera keys included)."""
        options = dict(self.values["vision"])
        options.update({k: self.values["camera"][k] for k in CAMERA_IN_VISION})
        options.update({v: self.values["camera"][k] for k, v in CAMERA_TO_VISION.items()})
        return options

    def origin_of(self, section: str, name: str) -> str:
        return self.source.get((section, name), "default")


def defaults() -> Settings:
    """The built-in defaults."""
    return Settings({s: {k.name: k.default for k in keys.values()} for s, keys in schema().items()}, {})


def _suggest(name: str, known) -> str:
    import difflib

    close = difflib.get_close_matches(name, list(known), n=1)
    return f"did you mean {close[0]!r}?" if close else "groundstation config-file --init lists every key"


def _apply_tables(settings: Settings, tables: dict, where: str, origin: str, keys) -> None:
    for section, table in tables.items():
        if section not in keys:
            raise ConfigFileError(f"{where}: unknown section [{section}] (sections: {', '.join(keys)}, profile)")
        if not isinstance(table, dict):
            raise ConfigFileError(f"{where}: {section} must be a [{section}] table, got a value")
        for name, value in table.items():
            key = keys[section].get(name)
            if key is None:
                raise ConfigFileError(f"{where}: [{section}] unknown key {name!r} ({_suggest(name, keys[section])})")
            try:
                settings.set(section, name, coerce(key, value), origin)
            except ValueError as exc:
                raise ConfigFileError(f"{where}: [{section}] {name}: {exc}") from None


def load(path=None, *, profile: str | None = None, required: bool | None = None) -> Settings:
    """The defaults, overridden by the file ``path`` (default :func:`default_path`), then by its profile.

    Parameters
    ----------
    path : str or Path, optional
        The file; None for the default path (which may be missing).
    profile : str, optional
        The ``[profile.NAME]`` to apply over the sections.
    required : bool, optional
        Whether a missing file is an error; by default only when ``path`` is given.

    Raises
    ------
    ConfigFileError
        One line naming the file, the key and the rule.
    """
    settings = defaults()
    keys = schema()
    explicit = path is not None
    path = pathlib.Path(path).expanduser() if explicit else default_path()
    if required is None:
        required = explicit
    settings.path, settings.profile = path, profile
    if not path.exists():
        if required:
            raise ConfigFileError(f"{path}: no such configuration file (write one: groundstation config-file --init)")
        if profile:
            raise ConfigFileError(f"--profile {profile}: no configuration file ({path}) to take it from")
        settings.path = None
        log.info("settings: no file at %s: the built-in defaults", path)
        return settings
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigFileError(f"{path}: not TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigFileError(f"{path}: not a text file (byte {exc.start}: {exc.reason})") from None
    except OSError as exc:
        raise ConfigFileError(f"{path}: cannot read it: {exc.strerror or exc}") from None
    profiles = data.pop("profile", {})
    if not isinstance(profiles, dict) or not all(isinstance(v, dict) for v in profiles.values()):
        raise ConfigFileError(f"{path}: profile: expected [profile.NAME] tables")
    _apply_tables(settings, data, str(path), str(path), keys)
    if profile is not None:
        if profile not in profiles:
            known = ", ".join(profiles) or "none"
            raise ConfigFileError(f"{path}: no [profile.{profile}] (profiles: {known})")
        _apply_tables(settings, profiles[profile], f"{path}: [profile.{profile}]", f"{path} [profile.{profile}]",
                      keys)
    _check_mission(settings)
    for name, tables in profiles.items():   # the other profiles are checked too: a typo shows now, not on flight day
        if name == profile:
            continue
        other = defaults()
        _apply_tables(other, data, str(path), str(path), keys)
        _apply_tables(other, tables, f"{path}: [profile.{name}]", f"{path} [profile.{name}]", keys)
        _check_mission(other)
    check_vision(settings)
    log.info("settings: %s%s, %d keys set", path, f" [profile.{profile}]" if profile else "", len(settings.source))
    return settings


def _check_mission(settings: Settings) -> None:
    try:
        settings.mission_config()
    except ValueError as exc:
        name = str(exc).split(":", 1)[0].strip()
        where = settings.origin_of("mission", name) if name in settings.values["mission"] else settings.path
        raise ConfigFileError(f"{where}: [mission] {exc}") from None


def check_vision(settings: Settings) -> None:
    """The vision and camera values the file set, checked by the analyzer itself (one line naming the key).

    Only when the file set one of them: the check loads the vision (OpenCV), which ``listen`` should not wait for.
    """
    set_here = [(s, k) for (s, k), origin in settings.source.items()
                if s in ("vision", "camera") and origin != "default"]
    if not set_here:
        return
    from .vision import Analyzer

    try:
        Analyzer(**settings.vision_options())
    except (ValueError, GroundStationError) as exc:
        text = str(exc)
        name = text.split(":", 1)[0].strip()
        calibration = str(settings.values["camera"]["calibration"])
        if name == calibration or name in CAMERA_TO_VISION.values():
            # A camera file that cannot be loaded: named by the [camera] key that gave it.
            name, text = "calibration", f"calibration: {text}"
        section = "camera" if name in CAMERA_IN_VISION or name in CAMERA_TO_VISION else "vision"
        where = settings.origin_of(section, name) if name in settings.values[section] else str(settings.path)
        if where == "default":
            where = str(settings.path)
        raise ConfigFileError(f"{where}: [{section}] {text}") from None


def apply_overrides(settings: Settings, assignments, option: str = "--set") -> Settings:
    """Apply ``SECTION.KEY=VALUE`` strings from the command line over ``settings``."""
    keys = schema()
    for text in assignments or ():
        name, sep, value = text.partition("=")
        section, dot, key_name = name.strip().partition(".")
        if not sep or not dot:
            raise ValueError(f"{option}: {text!r} is not SECTION.KEY=VALUE (e.g. mission.cruise_speed=0.25)")
        if section not in keys:
            raise ValueError(f"{option}: unknown section {section!r} (sections: {', '.join(keys)})")
        key = keys[section].get(key_name)
        if key is None:
            raise ValueError(f"{option}: [{section}] has no key {key_name!r} (known: {', '.join(keys[section])})")
        try:
            settings.set(section, key_name, parse_text_value(key, value.strip()), option)
        except ValueError as exc:
            raise ValueError(f"{option} {section}.{key_name}: {exc}") from None
    return settings


# --- the commented default file ---------------------------------------------------------------
def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, int):
        return str(value)
    return '"' + str(value).replace("\\", "\\\\").replace('"', '\\"') + '"'


def default_text() -> str:
    """A configuration file holding every key at its default, each with its comment, all commented out.

    Uncomment a line to change it; the file parses (and means the defaults) as written.
    """
    lines = ["# groundstation configuration (TOML). Written by `groundstation config-file --init`.",
             f"# Default path: {default_path()} (or $GROUNDSTATION_CONFIG, or --config FILE).",
             "# Every key is shown at its built-in default, commented out: uncomment to change it.",
             "# The command line overrides this file; --set SECTION.KEY=VALUE overrides any key.",
             "# Per drone: [profile.NAME.SECTION] tables override the sections with --profile NAME, e.g.",
             "#   [profile.bench-drone.camera]",
             "#   video_latency_ms = 380.0", ""]
    for section, keys in schema().items():
        lines.append(f"[{section}]   # {SECTION_HELP[section]}")
        for key in keys.values():
            for part in textwrap.wrap(key.doc, 100) if key.doc else []:
                lines.append(f"# {part}")
            lines.append(f"# {key.name} = {_toml_value(key.default)}")
        lines.append("")
    return "\n".join(lines)


def write_default(path) -> pathlib.Path:
    """Write :func:`default_text` to ``path`` (never over an existing file)."""
    path = pathlib.Path(path).expanduser()
    if path.exists():
        raise ConfigFileError(f"{path}: already exists (not overwritten; move it away or give another --config)")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "x", encoding="utf-8") as f:
            f.write(default_text())
    except OSError as exc:
        raise ConfigFileError(f"{path}: cannot write it: {exc.strerror or exc}") from None
    return path
