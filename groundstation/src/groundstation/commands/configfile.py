"""``groundstation config-file``: the TOML configuration file (see :mod:`groundstation.settings`)."""

from __future__ import annotations

import json


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "config-file", help="write, check or show the configuration file (TOML; every setting, profiles per drone)",
        description="The configuration file holds every mission, vision, camera, link and drone setting "
                    "([mission], [vision], [camera], [link], [drone]); [profile.NAME.SECTION] tables override "
                    "them with --profile NAME. Default path: $GROUNDSTATION_CONFIG, else "
                    "~/.config/groundstation/config.toml; --config FILE names another. The command line "
                    "overrides the file. Without --init: check the file and print the settings in force.")
    p.add_argument("--init", action="store_true",
                   help="write a commented file with every key at its default (never over an existing file)")
    add_config_options(p)
    p.add_argument("--json", action="store_true", help="print the settings in force as one JSON object")
    p.set_defaults(func=run)


def add_config_options(p) -> None:
    """``--config FILE``, ``--profile NAME`` and ``--set SECTION.KEY=VALUE`` for a command that reads settings."""
    g = p.add_argument_group("configuration")
    g.add_argument("--config", metavar="FILE",
                   help="configuration file (default $GROUNDSTATION_CONFIG or ~/.config/groundstation/config.toml)")
    g.add_argument("--profile", metavar="NAME", help="apply the file's [profile.NAME] (one per drone)")
    g.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override any setting, e.g. --set mission.avoid_speed=0.2 (repeatable; "
                        "`groundstation config-file` lists them)")


def load_settings(args):
    """The settings of ``args``: file, profile, then ``--set``."""
    from ..settings import apply_overrides, load

    settings = load(getattr(args, "config", None), profile=getattr(args, "profile", None))
    return apply_overrides(settings, getattr(args, "set", None))


def run(args) -> int:
    from ..settings import default_path, write_default

    if args.init:
        path = write_default(args.config or default_path())
        print(f"wrote {path} (every key commented out at its default; uncomment what to change)")
        return 0
    settings = load_settings(args)
    if args.json:
        print(json.dumps({"file": None if settings.path is None else str(settings.path), "profile": settings.profile,
                          "settings": settings.values}))
        return 0
    print(f"file     {settings.path or f'none ({default_path()} does not exist: built-in defaults)'}")
    print(f"profile  {settings.profile or '-'}")
    for section, values in settings.values.items():
        print(f"[{section}]")
        for name, value in values.items():
            origin = settings.origin_of(section, name)
            print(f"  {name} = {json.dumps(value)}" + ("" if origin == "default" else f"   ({origin})"))
    return 0
