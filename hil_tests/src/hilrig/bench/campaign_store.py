"""A campaign's finished flights in one file that outlives the machine (``campaign --store FILE``).

A campaign folder (``--out``) holds each flight's logs, pictures and ``result.json``: far too much to keep
in the repository, and gone with the machine. A long campaign (the case table: 125 flights of ~1.3 min
each, one at a time on 2 cores) does not fit in one sitting, so its results are kept apart: the store is
a JSON Lines file, one flight's ``result.json`` a line, with the folder it came from (``ID``, or
``ID.lateN`` for a flight flown out of real time and flown again)::

    {"folder": "frontal-1-v0.30-t01", "result": {...}}

Before a campaign flies, :func:`campaign_store_restore` writes every stored result of the plan whose
flight has no result in ``--out`` yet (the plan's flight, same id and same spec; a line of another plan
is left alone), so that the campaign resumes where the store ended, on any machine. After each flight,
:func:`campaign_store_save` appends what ``--out`` holds and the store does not. A result records the
code it flew (``code``: the commit, ``+changes`` when the product's files differed from it), and the
document says which commits its flights flew.
"""

from __future__ import annotations

import functools
import json
import pathlib
import subprocess

# The product and the rig: a change under these makes a flight's code differ from its commit.
CODE_PATHS = ("firmware", "groundstation", "protocol", "hil_tests/src", "hil_tests/simnano")
PROJECT = pathlib.Path(__file__).resolve().parents[4]


class CampaignStoreError(Exception):
    """The store cannot be read or written: one line for the user."""


@functools.lru_cache(maxsize=1)
def campaign_code_version() -> str:
    """The commit the project's code is at (short hash), ``+changes`` when its code differs from it, or
    ``unknown`` outside a git checkout."""
    try:
        head = subprocess.run(["git", "-C", str(PROJECT), "rev-parse", "--short=7", "HEAD"],
                              capture_output=True, text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(PROJECT), "status", "--porcelain", "--untracked-files=no",
                                "--", *CODE_PATHS], capture_output=True, text=True, timeout=10, check=True).stdout
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + ("+changes" if dirty.strip() else "") if head else "unknown"


def campaign_store_read(path) -> dict[str, dict]:
    """The store's results by folder name (a later line for the same folder wins); an absent file is empty.

    Raises
    ------
    CampaignStoreError
        The file cannot be read, or a line is not a stored flight (its number named).
    """
    path = pathlib.Path(path)
    if not path.exists():
        return {}
    out: dict[str, dict] = {}
    try:
        with open(path, encoding="utf-8") as f:
            for n, line in enumerate(f, 1):
                if not line.strip():
                    continue
                try:
                    rec = json.loads(line)
                    folder, result = rec["folder"], rec["result"]
                    ok = isinstance(folder, str) and _safe_name(folder) and isinstance(result, dict) \
                        and isinstance(result.get("spec"), dict) and "outcome" in result
                except (json.JSONDecodeError, KeyError, TypeError):
                    ok = False
                if not ok:
                    raise CampaignStoreError(f"--store {path}: line {n} is not a stored flight "
                                             "({\"folder\": ..., \"result\": {...}})")
                out[folder] = result
    except (OSError, UnicodeDecodeError) as exc:
        raise CampaignStoreError(f"--store {path}: cannot read it: {exc}") from None
    return out


def _safe_name(folder: str) -> bool:
    return bool(folder) and "/" not in folder and "\\" not in folder and folder not in (".", "..")


def campaign_store_restore(path, root, specs) -> int:
    """Write into ``root/flights`` the stored results of ``specs`` that ``root`` does not hold yet (the
    flight itself and its runs flown out of real time); how many were written."""
    stored = campaign_store_read(path)
    planned = {s["id"]: s for s in (_as_dict(sp) for sp in specs)}
    flights = pathlib.Path(root) / "flights"
    written = 0
    for folder, result in stored.items():
        flight_id = folder.split(".late")[0]
        if planned.get(flight_id) != result["spec"]:
            continue   # another plan's flight (other seed, trials, speeds): not this campaign's
        target = flights / folder / "result.json"
        if target.exists():
            continue
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(json.dumps(result, indent=1))
        except OSError as exc:
            raise CampaignStoreError(f"--out {root}: cannot write {target}: {exc}") from None
        written += 1
    return written


def campaign_store_save(path, root) -> int:
    """Append to the store every result in ``root/flights`` that it does not hold, or holds otherwise;
    how many lines were appended."""
    path = pathlib.Path(path)
    stored = campaign_store_read(path)
    lines = []
    for f in sorted(pathlib.Path(root).glob("flights/*/result.json")):
        try:
            result = json.loads(f.read_text())
        except (OSError, json.JSONDecodeError):
            continue   # a result being written, or cut short: the next save takes it
        if stored.get(f.parent.name) != result:
            lines.append(json.dumps({"folder": f.parent.name, "result": result}, separators=(",", ":")))
    if lines:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with open(path, "a", encoding="utf-8") as out:
                out.write("\n".join(lines) + "\n")
        except OSError as exc:
            raise CampaignStoreError(f"--store {path}: cannot write it: {exc}") from None
    return len(lines)


def campaign_code_summary(results) -> str:
    """Which code the flights flew: ``501f607 (40), 83743cd (10)``, most flights first."""
    counts: dict[str, int] = {}
    for r in results:
        code = r.get("code", "not recorded")
        counts[code] = counts.get(code, 0) + 1
    return ", ".join(f"{k} ({v})" for k, v in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))


def _as_dict(spec) -> dict:
    import dataclasses

    return dataclasses.asdict(spec) if dataclasses.is_dataclass(spec) else dict(spec)
