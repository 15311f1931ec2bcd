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


def test_the_plan_draws_the_light_the_noise_and_the_camera_and_the_flight_gets_them(tmp_path, monkeypatch):
    specs = campaign.plan(["frontal-1", "multi-two-in-line", "side-1-left-d0"], 8, seed=5, degraded_share=0.5)
    for s in specs:
        assert campaign.LIGHT_RANGE[0] <= s.light <= campaign.LIGHT_RANGE[1]
        assert campaign.IMAGE_NOISE_RANGE[0] <= s.image_noise <= campaign.IMAGE_NOISE_RANGE[1]
        assert campaign.LIDAR_NOISE_RANGE_CM[0] <= s.lidar_noise_cm <= campaign.LIDAR_NOISE_RANGE_CM[1]
        if s.camera_flaws:
            for k, (lo, hi) in campaign.FLAW_RANGES.items():
                assert lo <= s.camera_flaws[k] <= hi
    degraded = [s for s in specs if s.camera_flaws]
    assert 4 <= len(degraded) <= 20 and len({s.light for s in specs}) == len(specs)
    # the share decides the camera only: every other draw stays
    clean = campaign.plan(["frontal-1", "multi-two-in-line", "side-1-left-d0"], 8, seed=5, degraded_share=0.0)
    assert not any(s.camera_flaws for s in clean)
    assert [(s.seed, s.light, s.lidar_noise_cm) for s in clean] == [(s.seed, s.light, s.lidar_noise_cm) for s in specs]
    # the flight hands them to the simulated drone and the simulated Nano
    seen = {}

    def fake_fly(scenario, out_dir, **kw):
        seen.update(kw)
        raise RuntimeError("not flown here")
    import hilrig.closedloop

    monkeypatch.setattr(hilrig.closedloop, "fly", fake_fly)
    spec = degraded[0]
    r = campaign.run_flight(__import__("dataclasses").asdict(spec), str(tmp_path), 0.5)
    assert r["outcome"] == "rig error" and "not flown here" in r["reason"]
    assert seen["nano_options"] == {"noise": spec.lidar_noise_cm}
    assert seen["drone_options"] == {"light": spec.light, "image_noise": spec.image_noise,
                                     "camera_flaws": spec.camera_flaws}
    from hilrig.ardrone.scene import Scene

    assert seen["config"] == campaign.mission_config(spec.cruise_speed)
    # the degraded camera's lens file, as a calibration gives it: the rendering's own coefficients
    from groundstation.vision.camera import load_camera
    from hilrig.world.flaws import CameraFlaws

    lens = load_camera(seen["vision_options"]["camera"])
    fl = CameraFlaws()
    assert lens.dist[:4] == (fl.k1, fl.k2, fl.p1, fl.p2)
    r = campaign.run_flight(__import__("dataclasses").asdict(clean[0]), str(tmp_path / "clean"), 0.5)
    assert seen["vision_options"] == {}     # a clean camera: the pinhole default
    for v in (0.3, 1.0, 1.5, 2.0):   # each speed of a sweep can be flown: the tilt it needs, validated
        cfg = campaign.mission_config(v).validate()
        assert cfg.cruise_speed == v and cfg.max_tilt >= cfg.feed_forward * v and not cfg.cruise_limit_from_video
    assert campaign.mission_config(0.3).max_tilt == 0.35
    camera = Scene.load("frontal-1", camera_flaws=spec.camera_flaws).camera
    assert camera.flaws.blur_subframes == 1 and camera.flaws.read_noise_dn == spec.camera_flaws["read_noise_dn"]


@pytest.mark.parametrize("args, expected", [
    (["--trials", "0"], "--trials"),
    (["--parallel", "40"], "--parallel"),
    (["--cases", "no-such-case"], "neither a file nor a catalogue name"),
    (["--speed", "9"], "--speed"),
    (["--cruise-speeds", "2.5"], "--cruise-speeds: 2.5 m/s: cruise_speed"),
    (["--cruise-speeds", "fast"], "--cruise-speeds"),
    (["--selection", "ours,latest"], "--selection: expected ours, paper or ours,paper"),
    (["--degraded-share", "1.5"], "--degraded-share"),
])
def test_bad_arguments_are_one_line(args, expected, capsys, tmp_path):
    assert campaign.main([*args, "--out", str(tmp_path), "--doc", str(tmp_path / "c.md")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and expected in err and "Traceback" not in err


@pytest.fixture(scope="module")
def short_campaign(short_case, tmp_path_factory):
    root = tmp_path_factory.mktemp("campaign")
    doc = root / "campaign.md"
    # --late-tries 1: a flight the machine was too busy to fly in real time is marked, not flown again
    status = campaign.main(["--cases", short_case, "--trials", "2", "--parallel", "2", "--out", str(root),
                            "--doc", str(doc), "--late-tries", "1"])
    return root, doc, status


def test_a_short_campaign_flies_two_flights_at_once(short_campaign):
    root, doc, status = short_campaign
    results = [json.loads(p.read_text()) for p in sorted((root / "flights").glob("*/result.json"))]
    assert len(results) == 2
    # the command fails only when no flight judged anything: here, both flown out of real time (a loaded
    # machine), which the assertions below still look through to what each flew
    assert status == (1 if all(campaign.rig_late(r) for r in results) else 0)
    for r in results:
        # out of real time (a loaded machine): a rig error that judges nothing, but what it flew is kept
        outcome = r["flown_outcome"] if campaign.rig_late(r) else r["outcome"]
        assert outcome != "rig error", r["reason"]
        assert r["rig_realtime"]["windows"] > 5
        assert r["collisions"] == 0 and not r["left_room"]
        # the campaign judges the flights, it does not make them succeed: on a loaded machine the vision may
        # refuse to guess (a safe landing); that the flights reach the goal is the benchmark's figure
        assert r["landed"] and outcome in ("goal reached", "landed"), (outcome, r["reason"])
        assert campaign.case_ok(r) == (r["outcome"] == "goal reached")
        assert r["min_clearance_m"] > 0.0 and r["mission_time_s"] > 5.0
        assert len(r["path"]) > 20
    assert (root / "figures" / "short-frontal.png").stat().st_size > 5000
    text = doc.read_text()
    ok = sum(campaign.case_ok(r) for r in results)
    late = sum(campaign.rig_late(r) for r in results)
    assert f"| short-frontal | {2 - late} | {late} | {ok} | {ok} | 0 |" in text
    assert "Command: `python -m hilrig.bench campaign" in text


def test_a_campaign_run_again_resumes_without_flying_again(short_campaign, short_case):
    root, _, _ = short_campaign
    stamps = {p: p.stat().st_mtime_ns for p in (root / "flights").glob("*/result.json")}
    (root / "flights" / sorted(p.parent.name for p in stamps)[0] / "result.json").unlink()   # one interrupted
    specs = campaign.plan([short_case], 2, seed=1)
    flown = []
    results = campaign.run_campaign(specs[1:], root, speed=0.5, parallel=1, progress=flown.append, late_limit=1)
    assert len(results) == 1 and flown == [f"campaign: 1 of 1 flights already finished in {root}: not flown again"]
    kept = root / "flights" / specs[1].id / "result.json"
    assert kept.stat().st_mtime_ns == stamps[kept]     # the finished flight was not flown again


def test_a_report_writes_the_document_of_the_flights_finished_and_flies_nothing(short_campaign, short_case, capsys):
    root, _, _ = short_campaign
    before = sorted(p.name for p in (root / "flights").iterdir())
    doc = root / "report.md"
    # the command fails only when every flight it reports was a rig error (both flown out of real time)
    judged = 1 if all(campaign.rig_late(r) or r["outcome"] == "rig error"
                      for r in campaign.finished_results(campaign.plan([short_case], 3, seed=1), root)) else 0
    assert campaign.main(["--cases", short_case, "--trials", "3", "--out", str(root), "--doc", str(doc),
                          "--report"]) == judged
    assert sorted(p.name for p in (root / "flights").iterdir()) == before      # nothing flown
    text = doc.read_text()
    flown = len(campaign.finished_results(campaign.plan([short_case], 3, seed=1), root))
    assert flown == len(campaign.finished_results(campaign.plan([short_case], 2, seed=1), root)) > 0
    assert f"Flights: {flown} of 3 planned: a report of the flights finished so far (`--report`), {3 - flown} not " \
           "flown yet" in text and "--report" in text.splitlines()[2]
    # a plan with nothing finished in the folder: one line, no document
    empty = root / "empty"
    assert campaign.main(["--cases", short_case, "--trials", "1", "--seed", "9", "--out", str(empty),
                          "--doc", str(root / "none.md"), "--report"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no flight of this plan has finished" in err and not (root / "none.md").exists()


def test_a_store_carries_the_finished_flights_to_another_machine(short_campaign, short_case, tmp_path, capsys):
    """--store: the flights of one campaign folder, saved to a file, make the same document from an empty
    folder (another machine), and are not flown again there."""
    from hilrig.bench import campaign_store

    root, _, _ = short_campaign
    store = tmp_path / "kept" / "flights.jsonl"
    saved = campaign_store.campaign_store_save(store, root)
    finished = campaign.finished_results(campaign.plan([short_case], 2, seed=1), root)
    assert saved == len(list((root / "flights").glob("*/result.json"))) and len(finished) > 0
    assert campaign_store.campaign_store_save(store, root) == 0          # nothing new: nothing appended
    assert all(r.get("code") for r in finished)
    here = tmp_path / "here"
    doc_there, doc_here = tmp_path / "there.md", tmp_path / "here.md"
    judged = 1 if all(r["outcome"] == "rig error" for r in finished) else 0   # both out of real time: 1
    assert campaign.main(["--cases", short_case, "--trials", "2", "--out", str(root), "--doc", str(doc_there),
                          "--report"]) == judged
    assert campaign.main(["--cases", short_case, "--trials", "2", "--out", str(here), "--doc", str(doc_here),
                          "--report", "--store", str(store)]) == judged
    assert f"{len(finished)} finished flights of this plan taken from" in capsys.readouterr().out
    table = lambda p: [ln for ln in p.read_text().splitlines() if ln.startswith("| short-frontal")]  # noqa: E731
    assert table(doc_here) == table(doc_there) and len(table(doc_here)) == 1
    assert "Code flown (commit, and flights): " in doc_here.read_text()
    assert campaign.finished_results(campaign.plan([short_case], 2, seed=1), here) == finished
    # another plan (another seed) takes nothing from the store
    assert campaign_store.campaign_store_restore(store, tmp_path / "other", campaign.plan([short_case], 2, seed=5)) == 0
    # the restored flights are not flown again (each spec's result.json is there)
    # (the resume test before this one may have taken a flight's result away: use one that is there)
    first = campaign.FlightSpec(**finished[0]["spec"])
    kept = here / "flights" / first.id / "result.json"
    stamp = kept.stat().st_mtime_ns
    again = campaign.run_campaign([first], here, speed=0.5, parallel=1, progress=lambda line: None,
                                  late_limit=1, store=store)
    assert again == [json.loads(kept.read_text())] and kept.stat().st_mtime_ns == stamp


def test_a_store_that_is_not_one_is_one_line(tmp_path, capsys):
    from hilrig.bench import campaign_store

    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"folder": "a", "result": {"spec": {}, "outcome": "landed"}}\nnot json\n')
    with pytest.raises(campaign_store.CampaignStoreError, match="line 2 is not a stored flight"):
        campaign_store.campaign_store_read(bad)
    escape = tmp_path / "escape.jsonl"
    escape.write_text('{"folder": "../x", "result": {"spec": {}, "outcome": "landed"}}\n')
    with pytest.raises(campaign_store.CampaignStoreError, match="line 1"):
        campaign_store.campaign_store_read(escape)
    assert campaign.main(["--cases", "frontal-1", "--trials", "1", "--out", str(tmp_path / "o"), "--report",
                          "--store", str(bad), "--doc", str(tmp_path / "d.md")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "line 2 is not a stored flight" in err and not (tmp_path / "d.md").exists()
    assert campaign_store.campaign_store_read(tmp_path / "absent.jsonl") == {}
    assert campaign.main(["--cases", "frontal-1", "--trials", "1", "--out", str(tmp_path / "o"), "--report",
                          "--store", str(tmp_path / "absent.jsonl"), "--doc", str(tmp_path / "d.md")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no such file" in err


def test_the_code_a_flight_flew_is_its_commit():
    from hilrig.bench import campaign_store

    code = campaign_store.campaign_code_version()
    assert code == "unknown" or len(code.split("+")[0]) == 7
    assert campaign_store.campaign_code_summary([{"code": "a"}, {"code": "b"}, {"code": "b"}, {}]) == \
        "b (2), a (1), not recorded (1)"


@pytest.mark.campaign_flights
def test_ray_local_cluster_flies_the_same_flight(short_campaign, short_case, tmp_path):
    import ray
    root, _, _ = short_campaign
    spec = campaign.plan([short_case], 2, seed=1)[1]
    local = json.loads((root / "flights" / spec.id / "result.json").read_text())
    try:
        [remote] = campaign.run_campaign([spec], tmp_path, speed=0.5, parallel=1, ray_address="local",
                                         progress=lambda line: None, late_limit=1)
    finally:
        ray.shutdown()
    assert remote["spec"] == local["spec"]             # the same inputs, drawn from the seed
    flown = lambda r: r.get("flown_outcome", r["outcome"])   # noqa: E731 -- what it flew, in real time or not
    assert flown(remote) == flown(local)
    for key in ("collisions", "left_room", "landed"):
        assert remote[key] == local[key], key
    assert [o["passed"] for o in remote["obstacles"]] == [o["passed"] for o in local["obstacles"]]


def test_an_out_that_is_a_file_is_one_line(tmp_path, capsys):
    afile = tmp_path / "file"
    afile.write_text("x")
    assert campaign.main(["--cases", "frontal-1", "--trials", "1", "--out", str(afile)]) == 1
    assert "--out" in capsys.readouterr().err


def test_the_fault_plan_flies_every_fault_at_random_moments():
    specs = campaign.plan(["frontal-1", "multi-two-in-line"], 12, seed=3, faults=True)
    assert {s.fault for s in specs} == set(campaign.FAULTS)
    for s in specs:
        lo, hi = campaign.FAULT_DURATION_S[s.fault]
        window = campaign.FAULT_STATE_WINDOW_S.get(s.fault, campaign.FAULT_WINDOW_S)
        assert window[0] <= s.fault_at_s <= window[1]
        assert lo <= s.fault_for_s <= hi and s.id.endswith(s.fault)
        v_lo, v_hi = campaign.FAULT_VALUE.get(s.fault, (0.0, 0.0))
        assert v_lo <= s.fault_value <= v_hi
    assert specs == campaign.plan(["frontal-1", "multi-two-in-line"], 12, seed=3, faults=True)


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
    assert "| radio-drop | 2 | 0 | 1 | 1 | 0 | 0 | 2 | HOLD_LINK (2) |" in text
    late = _faulted(outcome="rig error", rig_realtime={"realtime": False})   # out of real time: judged apart
    assert "| radio-drop | 1 | 1 | 1 | 0 | 0 | 0 | 1 | HOLD_LINK (1) |" in campaign.fault_table([_faulted(), late])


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


class _FakeRig:
    """What the fault hook touches: the simulated drone and Nano, recorded."""

    speed = 50.0    # the fault's duration passes quickly

    def __init__(self):
        self.calls = []
        rig = self

        class Part:
            def __init__(self, name):
                self.name = name

            def __getattr__(self, method):
                return lambda *a, **k: rig.calls.append((self.name, method, a))
        self.drone, self.nano = Part("drone"), Part("nano")


class _FakeRunner:
    def __init__(self, states):
        import types
        self.finished = None
        self._states = list(states)   # (t, state) the mission goes through, one per poll
        self.mission = types.SimpleNamespace(t=None, since=0.0, state=types.SimpleNamespace(value="PREFLIGHT"))

    def advance(self):
        if self._states:
            t, state = self._states.pop(0)
            if state != self.mission.state.value:
                self.mission.since = t
            self.mission.t, self.mission.state.value = t, state
        else:
            self.finished = "done"


@pytest.mark.parametrize("kind, value, expected", [
    ("video-stall", 0.0, [("drone", "stall_video", ()), ("drone", "stall_video", (False,))]),
    ("video-reconnect", 0.0, [("drone", "drop_video_clients", ())]),
    ("navdata-loss", 0.0, [("drone", "lose_navdata", ()), ("drone", "lose_navdata", (False,))]),
    ("battery-low", 12.0, [("drone", "set_battery", (12.0,))]),
    ("safety-brake", 0.4, [("drone", "intrude_lidar", (0.4,)), ("drone", "intrude_lidar", (None,))]),
    ("safety-sidestep", 0.4, [("drone", "intrude_lidar", (0.4,)), ("drone", "intrude_lidar", (None,))]),
])
def test_each_fault_of_the_drone_is_injected_through_the_simulated_drone_at_its_moment(kind, value, expected):
    import threading
    import time

    states = [(t / 10, "TAKEOFF") for t in range(10)] + [(1.0 + t / 10, "CRUISE") for t in range(100)]
    states[60:60] = [(6.0 + t / 10, "BRAKE_FOR_DECISION") for t in range(10)] + [(7.0 + t / 10, "SIDESTEP")
                                                                                  for t in range(20)]
    spec = campaign.FlightSpec(id="x", case="frontal-1", trial=1, seed=1, latency_ms=400.0, start_dy_m=0.0,
                               start_dyaw_deg=0.0, cruise_speed=0.3, fault=kind, fault_at_s=0.3 if kind in
                               campaign.FAULT_STATE else 2.0, fault_for_s=1.0, fault_value=value)
    record: dict = {}
    runner, rig = _FakeRunner(states), _FakeRig()
    campaign._fault_hook(spec, record)(runner, rig)
    done = threading.Event()

    def drive():   # the mission's clock, until the fault is injected and cleared
        while runner.finished is None and len(rig.calls) < len(expected):
            runner.advance()
            time.sleep(0.03)
        done.set()
    threading.Thread(target=drive, daemon=True).start()
    assert done.wait(20.0)
    assert rig.calls == expected
    want_state = campaign.FAULT_STATE.get(kind)
    if want_state:
        assert record["state_at_fault"] == want_state
        assert record["injected_at_s"] >= record["state_entered_s"] + 0.3 - 1e-9
    else:
        assert record["injected_at_s"] >= 1.0 + 2.0 - 1e-9    # 2 s after the cruise began at 1.0 s


def test_a_fault_whose_state_never_comes_says_so():
    spec = campaign.FlightSpec(id="x", case="frontal-1", trial=1, seed=1, latency_ms=400.0, start_dy_m=0.0,
                               start_dyaw_deg=0.0, cruise_speed=0.3, fault="safety-sidestep", fault_at_s=0.1,
                               fault_for_s=1.0, fault_value=0.4)
    import time

    record: dict = {}
    runner, rig = _FakeRunner([(t / 10, "CRUISE") for t in range(5)]), _FakeRig()
    campaign._fault_hook(spec, record)(runner, rig)
    for _ in range(200):
        runner.advance()
        if "not_injected" in record:
            break
        time.sleep(0.02)
    assert record["not_injected"] == "the flight never entered SIDESTEP" and rig.calls == []


@pytest.mark.campaign_flights
@pytest.mark.parametrize("kind, at, value, failsafe", [
    ("battery-low", 2.0, 12.0, "battery low"), ("navdata-loss", 2.0, 0.0, "navdata lost"),
    ("video-stall", 2.0, 0.0, "video stalled")])
def test_a_drone_fault_in_the_rig_ends_in_its_failsafe(kind, at, value, failsafe, tmp_path):
    import dataclasses

    spec = campaign.FlightSpec(id=f"f-{kind}", case=str(campaign.SHORT_CASE), trial=1, seed=3, latency_ms=400.0,
                               start_dy_m=0.0, start_dyaw_deg=0.0, cruise_speed=0.3, fault=kind, fault_at_s=at,
                               fault_for_s=6.0, fault_value=value)
    r = campaign.run_flight(dataclasses.asdict(spec), str(tmp_path), 0.5)
    assert campaign.fault_safe(r), r["reason"]
    assert any(failsafe in a["why"] for a in r["fault"]["after"]), r["fault"]["after"]


def test_the_papers_selection_flies_the_same_trials_with_the_newest_frame(tmp_path, monkeypatch):
    ours = campaign.plan(["frontal-1", "side-1-left-d0"], 3, seed=4, cruise_speed=1.0)
    paper = campaign.plan(["frontal-1", "side-1-left-d0"], 3, seed=4, cruise_speed=1.0, selection="paper")
    assert [s.id for s in ours][0] == "frontal-1-v1.00-t01"            # ours: the ids of before (resume)
    assert [s.id for s in paper][0] == "frontal-1-v1.00-paper-t01"
    assert {s.selection for s in ours} == {"ours"} and {s.selection for s in paper} == {"paper"}
    strip = lambda s: {k: v for k, v in __import__("dataclasses").asdict(s).items() if k not in ("id", "selection")}  # noqa: E731
    assert [strip(s) for s in ours] == [strip(s) for s in paper]       # the same draws: a paired comparison
    with pytest.raises(ValueError, match="selection"):
        campaign.plan(["frontal-1"], 1, seed=4, selection="latest")
    assert campaign.mission_config(1.0, selection="paper").frame_selection == "newest"
    assert campaign.mission_config(1.0).frame_selection == "matched"
    seen = {}

    def fake_fly(scenario, out_dir, **kw):
        seen.update(kw)
        raise RuntimeError("not flown here")
    import hilrig.closedloop

    monkeypatch.setattr(hilrig.closedloop, "fly", fake_fly)
    campaign.run_flight(__import__("dataclasses").asdict(paper[0]), str(tmp_path), 0.5)
    assert seen["config"].frame_selection == "newest" and seen["config"].cruise_speed == 1.0
    assert campaign._case_names("sweep") == list(campaign.SWEEP_CASES)


def _swept(selection, speed, ok, n=5):
    out = []
    for k in range(n):
        good = k < ok
        out.append({"spec": {"selection": selection, "cruise_speed": speed, "case": "frontal-1"},
                    "outcome": "goal reached" if good else "landed", "goal_reached": good, "collisions": 0,
                    "left_room": False, "landed": True, "obstacles": [{"side_free": True}],
                    "peak_speed_m_s": speed * 0.9, "safety_events": 0 if good else 1,
                    "brakes": [{"speed_m_s": speed * 0.9, "brake_m": speed * 0.5, "stop_m": 0.8}],
                    "frames": [{"ours_cm": 2.0 if selection == "ours" else 40.0 * speed, "paper_cm": 40.0,
                                "error_ms": 10.0, "seen_minus_measured_cm": 3.0}], "thresholds_cm": [158, 143, 128]})
    return out


def test_the_sweep_reports_the_share_per_selection_and_speed_and_the_highest_speed(tmp_path):
    results = (_swept("ours", 0.3, 5) + _swept("ours", 1.0, 5) + _swept("ours", 1.5, 4) + _swept("ours", 2.0, 5)
               + _swept("paper", 0.3, 5) + _swept("paper", 1.0, 2) + _swept("paper", 1.5, 5) + _swept("paper", 2.0, 0))
    # 95 % of 5 flights is all 5; a lucky point past a failed one does not count
    assert campaign.highest_speed(results, "ours") == 1.0 and campaign.highest_speed(results, "paper") == 0.3
    assert campaign.highest_speed(_swept("paper", 0.3, 4), "paper") is None
    line = campaign.sweep_line(results)
    assert line == "highest speed with >= 95 % success: 1 m/s (ours), 0.3 m/s (paper's)"
    assert campaign.sweep_line(_swept("ours", 0.3, 5)).endswith("0.3 m/s (ours), not flown (paper's)")
    table = campaign.sweep_table(results)
    rows = [r for r in table.splitlines()[2:]]
    assert [r.split(" | ")[0:2] for r in rows] == [["| ours", "0.3"], ["| ours", "1"], ["| ours", "1.5"],
                                                   ["| ours", "2"], ["| paper", "0.3"], ["| paper", "1"],
                                                   ["| paper", "1.5"], ["| paper", "2"]]
    assert "| ours | 1.5 | 5 | 0 | 4 | 80 % | 0 | 1 | 1.35 | 1.35 | 0.75 | 0.80 | 158/143/128 | 2.0 / 2.0 | +3.0 | 10 |" in table
    assert "| paper | 1 | 5 | 0 | 2 | 40 % |" in table
    # a rig error judges no method: counted apart, out of the share
    broken = _swept("ours", 0.3, 5) + [dict(_swept("ours", 0.3, 0, n=1)[0], outcome="rig error")]
    assert "| ours | 0.3 | 5 | 1 | 5 | 100 % |" in campaign.sweep_table(broken)
    assert campaign.highest_speed(broken, "ours") == 0.3
    only_broken = _swept("ours", 0.3, 5) + [dict(r, outcome="rig error") for r in _swept("ours", 1.0, 0, n=2)]
    assert campaign.highest_speed(only_broken, "ours") == 0.3 and "| ours | 1 | 0 | 2 | 0 | - |" in \
        campaign.sweep_table(only_broken)
    png = campaign.sweep_figure(results, tmp_path / "sweep" / "speed-sweep.png")
    assert png.stat().st_size > 5000


def test_braking_and_the_peak_speed_come_from_the_true_poses(tmp_path):
    rows = [{"t": k * 0.1, "x": 1.0 + 0.1 * k, "z": 1.0, "vx": 1.0, "lidar_m": 3.0 - 0.1 * k} for k in range(10)]
    assert campaign.peak_speed(rows) == 1.0
    # the flight log: true poses each 0.05 s, 1 m/s until TRIGGER 3 at 0.5 s, then slowing to a stop at 1.0 s
    lines, x = [], 0.0
    for k in range(40):
        t = k * 0.05
        v = 1.0 if t <= 0.5 else max(0.0, 1.0 - 2.0 * (t - 0.5))
        lines.append({"t": t, "kind": "truth", "pose": {"x": round(x, 4), "y": 0.0, "z": 1.0,
                                                         "lidar_m": round(3.0 - x, 4)}})
        x += v * 0.05
        if k == 10:
            lines.append({"t": t, "kind": "log", "what": "trigger", "data": {"index": 3, "measured_cm": 252}})
            lines.append({"t": t, "kind": "log", "what": "state", "data": {"to": "BRAKE_FOR_DECISION"}})
    (tmp_path / "flight.jsonl").write_text("\n".join(__import__("json").dumps(r) for r in lines) + "\n")
    [b] = campaign.brakes(tmp_path)
    assert b["t3_s"] == 0.5 and b["speed_m_s"] == pytest.approx(1.0, abs=0.01) and b["measured_cm"] == 252
    assert b["lidar_at_t3_m"] == pytest.approx(2.5, abs=0.01)
    # v**2 / (2 a) = 0.25 m, less the last 5 mm the stop test allows
    assert b["brake_m"] == pytest.approx(0.25, abs=0.03) and b["stop_m"] == pytest.approx(2.25, abs=0.03)
    assert campaign.brakes(tmp_path / "nothing-here") == []


def test_sigterm_stops_the_flights_under_way_like_ctrl_c(tmp_path):
    """SIGTERM to the campaign (a job scheduler's stop, ``timeout``, ``kill``) kills each flight's process
    group (the flight, simnano, the simulated drone) before it exits, as Ctrl-C does."""
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "c"
    log = tmp_path / "campaign.log"
    with open(log, "w") as f:   # a file, not a pipe nobody reads: the flight's chatter cannot block it
        proc = subprocess.Popen([sys.executable, "-m", "hilrig.bench", "campaign", "--cases", "short", "--trials",
                                 "1", "--parallel", "1", "--out", str(out), "--doc", str(tmp_path / "c.md")],
                                stdout=f, stderr=subprocess.STDOUT, text=True)
    groups, deadline = set(), time.monotonic() + 120.0
    try:
        # under way: the flight process (in a group of its own) has started its simulated Nano
        while time.monotonic() < deadline and proc.poll() is None:
            groups = {g for g in _groups_of_children(proc.pid) if g != os.getpgid(proc.pid)}
            if groups and list(out.glob("flights/*/flight/rig/nano")) and _running_in_groups(groups)[1:]:
                break
            time.sleep(0.2)
        assert groups and proc.poll() is None, f"the flight never got under way: {log.read_text()[-2000:]}"
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    for _ in range(50):
        if not _running_in_groups(groups):
            break
        time.sleep(0.1)
    left = _running_in_groups(groups)
    for g in groups if left else ():
        os.killpg(g, signal.SIGKILL)   # not left behind by the test either
    assert not left, "processes of the flight outlived the campaign"
    err = log.read_text()
    assert proc.returncode == 128 + signal.SIGTERM, err[-2000:]
    assert "SIGTERM" in err and "resume" in err and "Traceback" not in err


def _groups_of_children(pid) -> set[int]:
    import os

    out = set()
    for p in filter(str.isdigit, os.listdir("/proc")):
        try:
            fields = pathlib.Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.add(int(fields[2]))
    return out


def test_an_address_taken_by_another_rig_meanwhile_is_tried_again(tmp_path, monkeypatch):
    import dataclasses

    import hilrig.closedloop

    calls = []

    def fake_fly(scenario, out_dir, **kw):
        calls.append(kw["address"])
        if len(calls) == 1:
            raise OSError(f"cannot listen on {kw['address']}:5556/udp (AT): Address already in use")
        raise RuntimeError("not flown here")

    monkeypatch.setattr(hilrig.closedloop, "fly", fake_fly)
    [spec] = campaign.plan(["frontal-1"], 1, seed=2)
    r = campaign.run_flight(dataclasses.asdict(spec), str(tmp_path), 0.5)
    assert len(calls) == 2 and "not flown here" in r["reason"]


def _write_log(path, rates, per_s=20):
    """A flight.jsonl whose DISTANCE stamps advance at ``rates[k]`` Nano seconds per ground second in the
    k-th 2 s window."""
    path.parent.mkdir(parents=True, exist_ok=True)
    t, nano, lines = 0.01, 0.0, [json.dumps({"t": None, "kind": "header"})]
    for rate in rates:
        for _ in range(2 * per_s):
            lines.append(json.dumps({"t": t, "kind": "in", "event": "NanoMessage",
                                     "message": {"name": "DISTANCE", "time_ms": int(nano * 1000), "distance_cm": 300}}))
            t += 1.0 / per_s
            nano += rate / per_s
    lines.append("not json {")
    path.write_text("\n".join(lines) + "\n")


def test_rigtime_finds_the_window_where_the_simulated_nano_fell_behind(tmp_path):
    from hilrig.bench import rigtime
    _write_log(tmp_path / "ok" / "flight" / "flight.jsonl", [1.0] * 6)
    _write_log(tmp_path / "late" / "flight" / "flight.jsonl", [1.0, 1.0, 0.6, 1.0])
    ok, late = rigtime.realtime_check(tmp_path / "ok"), rigtime.realtime_check(tmp_path / "late")
    assert ok["realtime"] and ok["min_rate"] == pytest.approx(1.0, abs=0.01) and ok["windows"] >= 5
    assert not late["realtime"] and late["min_rate"] == pytest.approx(0.6, abs=0.03)
    assert ok["source"] == late["source"] == "log"
    missing = rigtime.realtime_check(tmp_path / "nothing-there")
    assert missing == {"realtime": False, "min_rate": None, "windows": 0, "source": "log", "behind_max_s": None,
                       "resyncs": None}


@pytest.mark.parametrize("pacing, realtime", [
    ({"behind_max": 0.012, "resyncs": 0}, True),
    ({"behind_max": 0.35, "resyncs": 0}, False),     # fell behind, caught up: its clock lagged the world's
    ({"behind_max": 0.02, "resyncs": 1}, False),     # fell 0.5 s behind once and started counting again
])
def test_rigtime_takes_simnanos_own_pacing_when_the_flight_kept_it(tmp_path, pacing, realtime):
    """simnano's pacing decides, whatever the ground station's arrival stamps say (a ground station
    that read its link late moves them too, and that is the product's doing, not the rig's)."""
    from hilrig.bench import rigtime
    _write_log(tmp_path / "f" / "flight" / "flight.jsonl", [1.0, 0.7, 1.3, 1.0])   # a reading burst
    stats = tmp_path / "f" / "flight" / "rig" / "nano" / "stats.json"
    stats.parent.mkdir(parents=True)
    stats.write_text(json.dumps({"sim": {"t": 30.0}, "pacing": pacing}))
    r = rigtime.realtime_check(tmp_path / "f")
    assert r["source"] == "simnano" and r["realtime"] is realtime and r["min_rate"] == pytest.approx(0.7, abs=0.03)
    assert r["behind_max_s"] == pytest.approx(pacing["behind_max"]) and r["resyncs"] == pacing["resyncs"]
    if not realtime:
        assert "simnano fell" in rigtime.describe(r)
    stats.write_text('{"pacing": {"behind_max": "soon"}}')          # malformed: the log decides
    assert rigtime.realtime_check(tmp_path / "f")["source"] == "log"


def test_a_flight_out_of_real_time_is_set_aside_until_flown_late_tries_times(tmp_path):
    folder = tmp_path / "flights" / "f-v0.30-t01"
    late = {"outcome": "rig error", "reason": "out of real time", "rig_realtime": {"realtime": False}}
    for n in (1, 2):
        folder.mkdir(parents=True)
        (folder / "result.json").write_text(json.dumps(late))
        assert campaign._set_aside_if_late(folder, 3) and not folder.exists()
        assert (tmp_path / "flights" / f"f-v0.30-t01.late{n}" / "result.json").exists()
    folder.mkdir()
    (folder / "result.json").write_text(json.dumps(late))
    assert not campaign._set_aside_if_late(folder, 3) and folder.exists()   # the third: kept as a rig error
    assert campaign.late_tries(folder) == 3
    fine = tmp_path / "flights" / "g-v0.30-t01"
    fine.mkdir()
    (fine / "result.json").write_text(json.dumps({"outcome": "goal reached", "rig_realtime": {"realtime": True}}))
    assert not campaign._set_aside_if_late(fine, 3)
    assert "3 flights fell out of real time" in campaign.late_summary(tmp_path, [late])


def test_the_preferred_side_line_counts_the_obstacles_passed_that_have_one():
    def ob(preferred, ok, passed=True):
        return {"preferred_side": preferred, "side_preferred": ok if passed else None, "passed": passed}

    results = [{"obstacles": [ob(None, True), ob("left", True), ob("right", False)]},
               {"obstacles": [ob("left", True), ob("right", None, passed=False)]}]
    assert campaign.preferred_line(results) == "2 of 3 obstacles passed on their preferred side"
    assert campaign.preferred_line([{"obstacles": [ob(None, True)]}]) == "no preferred sides"
