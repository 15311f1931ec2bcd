"""The campaign runner (``python -m hilrig.bench campaign``): the plan, a short campaign of two flights
flown two at once in the rig, its resumption, the figure and the document; the same flight on a local
Ray cluster."""

from __future__ import annotations

import json
import pathlib

import pytest

from hilrig.bench import campaign
from hilrig.world import load_scenario
from hilrig.world.paper_cases import dumps
from hilrig.world.scenario import scenario_to_json


@pytest.fixture(scope="module")
def short_case(tmp_path_factory):
    """frontal-1 with the goal 1.9 m past the obstacle's front: a short flight with one avoidance."""
    obj = scenario_to_json(load_scenario("frontal-1"))
    obj["name"] = "short-frontal"
    box = next(b for b in obj["boxes"] if b["role"] == "frontal")
    box["position"][0] = 3.15          # front face at x = 2.9 m, 1.9 m from the start
    obj["goal_x"] = 4.8
    path = tmp_path_factory.mktemp("case") / "short-frontal.json"
    path.write_text(dumps(obj))
    return str(path)


def test_the_plan_depends_on_the_seed_only():
    a = campaign.plan(["frontal-1", "multi-two-in-line"], 3, seed=7)
    assert a == campaign.plan(["frontal-1", "multi-two-in-line"], 3, seed=7)
    assert a != campaign.plan(["frontal-1", "multi-two-in-line"], 3, seed=8)
    assert len({s.id for s in a}) == 6 and len({s.seed for s in a}) == 6
    for s in a:
        assert 300.0 <= s.latency_ms <= 500.0
        assert abs(s.start_dy_m) <= 0.1 and abs(s.start_dyaw_deg) <= 3.0
    # a case's trials do not change when other cases join the campaign
    assert [s for s in a if s.case == "frontal-1"] == campaign.plan(["frontal-1"], 3, seed=7)


@pytest.mark.parametrize("args, expected", [
    (["--trials", "0"], "--trials"),
    (["--parallel", "40"], "--parallel"),
    (["--cases", "no-such-case"], "neither a file nor a catalogue name"),
    (["--speed", "9"], "--speed"),
    (["--cruise-speeds", "2.0"], "--cruise-speeds: 2 m/s: cruise_speed"),
    (["--cruise-speeds", "fast"], "--cruise-speeds"),
])
def test_bad_arguments_are_one_line(args, expected, capsys, tmp_path):
    assert campaign.main([*args, "--out", str(tmp_path), "--doc", str(tmp_path / "c.md")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and expected in err and "Traceback" not in err


@pytest.fixture(scope="module")
def short_campaign(short_case, tmp_path_factory):
    root = tmp_path_factory.mktemp("campaign")
    doc = root / "campaign.md"
    status = campaign.main(["--cases", short_case, "--trials", "2", "--parallel", "2", "--out", str(root),
                            "--doc", str(doc)])
    return root, doc, status


@pytest.mark.campaign_flights
def test_a_short_campaign_flies_two_flights_at_once(short_campaign):
    root, doc, status = short_campaign
    assert status == 0
    results = [json.loads(p.read_text()) for p in sorted((root / "flights").glob("*/result.json"))]
    assert len(results) == 2
    for r in results:
        assert r["outcome"] != "rig error", r["reason"]
        assert r["collisions"] == 0 and not r["left_room"]
        # the campaign judges the flights, it does not make them succeed: on a loaded machine the vision may
        # refuse to guess (a safe landing); that the flights reach the goal is the benchmark's figure
        assert r["landed"] and r["outcome"] in ("goal reached", "landed"), (r["outcome"], r["reason"])
        assert campaign.case_ok(r) == (r["outcome"] == "goal reached")
        assert r["min_clearance_m"] > 0.0 and r["mission_time_s"] > 5.0
        assert len(r["path"]) > 20
    assert (root / "figures" / "short-frontal.png").stat().st_size > 5000
    text = doc.read_text()
    ok = sum(campaign.case_ok(r) for r in results)
    assert f"| short-frontal | 2 | {ok} | {ok} | 0 |" in text and "Command: `python -m hilrig.bench campaign" in text


def test_a_campaign_run_again_resumes_without_flying_again(short_campaign, short_case):
    root, _, _ = short_campaign
    stamps = {p: p.stat().st_mtime_ns for p in (root / "flights").glob("*/result.json")}
    (root / "flights" / sorted(p.parent.name for p in stamps)[0] / "result.json").unlink()   # one interrupted
    specs = campaign.plan([short_case], 2, seed=1)
    flown = []
    results = campaign.run_campaign(specs[1:], root, speed=0.5, parallel=1, progress=flown.append)
    assert len(results) == 1 and len(flown) == 1
    kept = root / "flights" / specs[1].id / "result.json"
    assert kept.stat().st_mtime_ns == stamps[kept]     # the finished flight was not flown again


@pytest.mark.campaign_flights
def test_ray_local_cluster_flies_the_same_flight(short_campaign, short_case, tmp_path):
    import ray
    root, _, _ = short_campaign
    spec = campaign.plan([short_case], 2, seed=1)[1]
    local = json.loads((root / "flights" / spec.id / "result.json").read_text())
    try:
        [remote] = campaign.run_campaign([spec], tmp_path, speed=0.5, parallel=1, ray_address="local",
                                         progress=lambda line: None)
    finally:
        ray.shutdown()
    assert remote["spec"] == local["spec"]             # the same inputs, drawn from the seed
    for key in ("outcome", "goal_reached", "collisions", "left_room", "landed"):
        assert remote[key] == local[key], key
    assert [o["passed"] for o in remote["obstacles"]] == [o["passed"] for o in local["obstacles"]]


def test_an_out_that_is_a_file_is_one_line(tmp_path, capsys):
    afile = tmp_path / "file"
    afile.write_text("x")
    assert campaign.main(["--cases", "frontal-1", "--trials", "1", "--out", str(afile)]) == 1
    assert "--out" in capsys.readouterr().err


def test_the_fault_plan_flies_every_fault_at_random_moments():
    specs = campaign.plan(["frontal-1", "multi-two-in-line"], 6, seed=3, faults=True)
    assert {s.fault for s in specs} == set(campaign.FAULTS)
    for s in specs:
        lo, hi = campaign.FAULT_DURATION_S[s.fault]
        assert campaign.FAULT_WINDOW_S[0] <= s.fault_at_s <= campaign.FAULT_WINDOW_S[1]
        assert lo <= s.fault_for_s <= hi and s.id.endswith(s.fault)
    assert specs == campaign.plan(["frontal-1", "multi-two-in-line"], 6, seed=3, faults=True)


def _faulted(**kw):
    r = {"spec": {"fault": "radio-drop"}, "outcome": "landed", "goal_reached": False, "landed": True,
         "collisions": 0, "left_room": False,
         "fault": {"injected_at_s": 12.0, "after": [{"t": 13.6, "to": "HOLD_LINK", "why": "link lost"}]}}
    r.update(kw)
    return r


def test_a_faulted_flight_is_judged_on_safety_only():
    assert campaign.fault_safe(_faulted())
    assert campaign.fault_safe(_faulted(outcome="goal reached", goal_reached=True))
    assert not campaign.fault_safe(_faulted(collisions=1))
    assert not campaign.fault_safe(_faulted(left_room=True))
    assert not campaign.fault_safe(_faulted(landed=False))
    assert not campaign.fault_safe(_faulted(fault={"injected_at_s": 12.0, "after": []}))   # nothing acted
    assert not campaign.fault_safe(_faulted(fault={"injection_error": "TypeError: ..."}))   # never injected
    text = campaign.fault_table([_faulted(), _faulted(collisions=1)])
    assert "| radio-drop | 2 | 1 | 1 | 0 | 0 | 2 | HOLD_LINK (2) |" in text


def test_a_flight_past_its_wall_limit_is_stopped_with_all_it_started(short_case, tmp_path, monkeypatch):
    """A stuck flight cannot hang the campaign: at its wall limit its process group (the flight, simnano, the
    simulated drone) is killed, the flight counts as a rig error, and nothing of it is left running."""
    groups = []
    kill = campaign._kill_group

    def spy(proc):
        groups.append(proc.pid)
        kill(proc)

    monkeypatch.setattr(campaign, "flight_wall_limit_s", lambda speed: 4.0)
    monkeypatch.setattr(campaign, "_kill_group", spy)
    [spec] = campaign.plan([short_case], 1, seed=3)
    lines = []
    [r] = campaign.run_campaign([spec], tmp_path, speed=0.5, parallel=1, progress=lines.append)
    assert r["outcome"] == "rig error" and "did not end within 4 s" in r["reason"], r["reason"]
    assert json.loads((tmp_path / "flights" / spec.id / "result.json").read_text())["outcome"] == "rig error"
    assert len(lines) == 1 and groups
    assert not _running_in_groups(groups), "processes of the stopped flight still running"


def _running_in_groups(groups) -> list[str]:
    """Processes of those process groups that still run (a killed orphan may stay a zombie a moment)."""
    import os

    left = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            fields = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] != "Z" and int(fields[2]) in groups:
            left.append(pid)
    return left
