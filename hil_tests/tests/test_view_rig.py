"""The operator's dashboard on the rig's real closed loop (the firmware on simnano, the simulated
AR.Drone 2.0, the ground station's runner built by ``groundstation.app.build_flight``; the dashboard
in its own process, as ``groundstation fly`` serves it), in Debian's chromium driven by Playwright:
one short flight shared by the tests, in order -- the page follows the
flight as it happens (while a slow browser, a browser that leaves and bad WebSocket messages try to
disturb it), then HOVER and LAND on the page act on the simulated drone (on a flight of their
own when the shared one is already landing on its own: a mission that took no side decision).
"""

from __future__ import annotations

import asyncio
import json
import math
import threading
import time

import aiohttp
import cv2
import numpy as np
import pytest

CHROMIUM = "/usr/bin/chromium"
SCENARIO = "side-1-left-d0"
SPEED = 1.0    # real time, like the other rig flights of make test
WAIT_MS = 90_000


# The states in which the mission is on its way to the ground on its own: from LAND on it refuses
# HOVER (a landing is not interrupted), and BRAKE_TO_LAND / BACKOFF_TO_LAND reach LAND within about
# two seconds, about what the test above still takes after the decision: the buttons are then tested
# on a flight of their own.
LANDING_ON_ITS_OWN = ("BRAKE_TO_LAND", "BACKOFF_TO_LAND", "LAND", "DONE", "EMERGENCY")


def _start_flight(folder):
    """Fly SCENARIO in a thread, its dashboard served by a ViewProcess; returns once the runner exists."""
    from groundstation.view import ViewProcess
    from hilrig.closedloop import fly

    box, ready = {}, threading.Event()

    def on_runner(runner, rig):
        box["server"] = ViewProcess(runner, folder, port=0).start()   # as groundstation fly serves it
        box["runner"], box["rig"], box["folder"] = runner, rig, folder
        ready.set()

    def run():
        try:
            box["result"] = fly(SCENARIO, folder, speed=SPEED, max_seconds=120.0, on_runner=on_runner)
        except BaseException as exc:  # noqa: BLE001 - reported by the tests
            box["error"] = exc
        finally:
            ready.set()

    th = threading.Thread(target=run, daemon=True)
    th.start()
    ready.wait(60)
    box["thread"] = th
    if "error" in box:
        _end_flight(box)
        raise box["error"]
    return box


def _end_flight(box):
    th = box["thread"]
    if th.is_alive() and "runner" in box:
        box["runner"].abort("test over")
    th.join(60)
    if "server" in box:
        box["server"].stop()


@pytest.fixture(scope="module")
def flight(tmp_path_factory, simnano_build):
    box = _start_flight(tmp_path_factory.mktemp("view") / "flight")
    yield box
    _end_flight(box)


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM)
        yield b
        b.close()


@pytest.fixture(scope="module")
def page(browser, flight):
    pg = browser.new_page(viewport={"width": 1400, "height": 900})   # smaller: the browser paints less
    errors = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.goto(flight["server"].url)
    yield pg
    pg.close()
    assert errors == []


def _state(page):
    return page.text_content("#state-name")


def _disturb(server, stop: threading.Event, out: dict):
    """A browser that never acknowledges a frame, and one that sends garbage, while the flight goes on."""
    async def main():
        url = f"ws://127.0.0.1:{server.port}/ws"
        async with aiohttp.ClientSession() as s:
            async with s.ws_connect(url) as slow, s.ws_connect(url) as rude:
                for text in ("not json", '{"type": "command", "command": "takeoff"}', '{"type": 7}',
                             '{"type": "command", "command": "emergency"}'):
                    await rude.send_str(text)
                frames = 0
                while not stop.is_set():
                    try:
                        msg = await slow.receive(timeout=0.2)
                    except asyncio.TimeoutError:
                        continue
                    frames += msg.type == aiohttp.WSMsgType.BINARY
                out["slow_frames"] = frames

    asyncio.run(main())


def test_the_page_follows_the_flight_as_it_happens(flight, page, browser):
    server, runner = flight["server"], flight["runner"]
    stop, out = threading.Event(), {}
    disturber = threading.Thread(target=_disturb, args=(server, stop, out))
    disturber.start()
    try:
        page.wait_for_function("window.dashboard.connected && window.dashboard.frames > 3", timeout=WAIT_MS)
        # a browser that comes and goes mid-flight
        other = browser.new_page()
        other.goto(server.url)
        other.wait_for_function("window.dashboard.frames > 0", timeout=WAIT_MS)
        other.close()
        page.wait_for_function("document.querySelector('#history li[data-state=CRUISE]') !== null", timeout=WAIT_MS)
        page.wait_for_function("document.getElementById('lidar-plot').dataset.points > 10", timeout=WAIT_MS)
        assert page.text_content("#lidar-now").endswith("cm")
        # the triggers and then the decision with its pictures, as they come. On a machine too loaded
        # for the rig, the simulated video stalls and the mission, rightly, takes no decision (it
        # retries, then lands): the page must then show what did happen, and never a decision.
        deadline = time.monotonic() + WAIT_MS / 1000
        while time.monotonic() < deadline and runner.finished is None and not runner.decisions:
            time.sleep(0.2)
        if runner.decisions:
            side = runner.decisions[max(runner.decisions)].side.upper()
            page.wait_for_function(f"document.getElementById('decision-side').textContent.startsWith('{side}')",
                                   timeout=WAIT_MS)
            page.wait_for_function("['trigger1','trigger2','trigger3','decision'].every("
                                   "s => document.getElementById('pic-' + s).naturalWidth === 640)", timeout=WAIT_MS)
        else:
            assert page.text_content("#decision-side") == "none yet"
    finally:
        stop.set()
        disturber.join(10)
    page.wait_for_timeout(500)
    logged = [r["data"]["to"] for r in _records(flight["folder"]) if r.get("what") == "state"]
    history = page.eval_on_selector_all("#history li", "els => els.map(e => e.dataset.state)")
    assert history[:2] == ["TAKEOFF", "CRUISE"] and history == logged[:len(history)], (history, logged)
    lidar = json.loads(page.evaluate("JSON.stringify(window.dashboard.state.lidar)"))
    assert lidar["thresholds_cm"] == [150, 135, 120]
    logged_triggers = [r["message"]["index"] for r in _records(flight["folder"])
                       if r.get("event") == "NanoMessage" and r["message"]["name"] == "TRIGGER"]
    assert [t[1] for t in lidar["triggers"]] == logged_triggers[:len(lidar["triggers"])]
    for sel in ("#video", "#lidar-plot", "#top-view") + (("#pic-decision",) if runner.decisions else ()):
        png = page.locator(sel).screenshot()
        assert cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR).std() > 8.0, sel
    video = json.loads(page.evaluate("JSON.stringify(window.dashboard.state.video)"))
    assert video["frames"] > 10 and video["latency_s"] is not None and video["latency_s"] > 0.2   # 400 ms simulated
    # what tried to disturb it: one frame for the browser that never acknowledged, the garbage refused
    assert out.get("slow_frames") == 1
    deadline = time.monotonic() + 5      # the dashboard's process reports its counters about once a second
    while server.counters.get("bad_messages", 0) < 4 and time.monotonic() < deadline:
        time.sleep(0.1)
    assert server.counters["bad_messages"] >= 4 and server.counters["errors"] == 0 and server.alive
    assert runner.subscriber_errors == 0
    assert runner.mission.state.value not in ("HOVER", "EMERGENCY")   # nothing the disturbers sent was acted on


def _records(folder):
    out = []
    for line in (folder / "flight.jsonl").read_text().splitlines():
        try:
            out.append(json.loads(line))
        except ValueError:
            pass   # the line being written
    return out


def test_hover_and_land_buttons_act_on_the_simulated_drone(flight, page, browser, tmp_path):
    runner = flight["runner"]
    if runner.finished is not None or runner.mission.state.value in LANDING_ON_ITS_OWN:
        # On a machine too loaded for the rig the mission may rightly take no side decision (or
        # none at all) and land on its own while the test above still checks the page: HOVER is
        # then refused by the mission, whatever the page does. The buttons get a flight of their own,
        # commanded in its cruise.
        flight["thread"].join(60)
        own = _start_flight(tmp_path / "flight")
        own_page = browser.new_page(viewport={"width": 1400, "height": 900})
        errors = []
        own_page.on("pageerror", lambda e: errors.append(str(e)))
        try:
            own_page.goto(own["server"].url)
            own_page.wait_for_function("document.querySelector('#history li[data-state=CRUISE]') !== null",
                                       timeout=WAIT_MS)
            _hover_then_land(own, own_page)
        finally:
            own_page.close()
            _end_flight(own)
        assert errors == []
    else:
        _hover_then_land(flight, page)


def _hover_then_land(flight, page):
    runner, rig = flight["runner"], flight["rig"]
    assert runner.finished is None and rig.drone.state.z > 0.5, "the flight ended before the test could command it"
    page.wait_for_function("!document.getElementById('btn-hover').disabled", timeout=WAIT_MS)
    page.click("#btn-hover")
    page.wait_for_function("document.getElementById('state-name').textContent === 'HOVER'", timeout=WAIT_MS)
    time.sleep(1.5 / SPEED)   # the drone brakes to a hover
    s0 = rig.drone.state
    time.sleep(1.0 / SPEED)
    s1 = rig.drone.state
    assert s1.z > 0.5 and math.hypot(s1.vx, s1.vy) < 0.06, s1
    assert math.hypot(s1.x - s0.x, s1.y - s0.y) < 0.08      # held its position for a simulated second
    page.click("#btn-land")
    page.wait_for_function("document.getElementById('state-name').textContent === 'DONE'", timeout=WAIT_MS)
    # the flight's pictures and the rig's stop after DONE: over 30 s once on a loaded machine
    flight["thread"].join(120)
    assert "error" not in flight and "result" in flight, flight.get("error", "the flight did not end within 120 s of DONE")
    result = flight["result"]
    assert result.checks["landed"] and result.checks["collisions"] == []
    records = [json.loads(line) for line in (result.folder / "flight.jsonl").read_text().splitlines()]
    assert [r["command"] for r in records if r.get("event") == "Operator"] == ["hover", "land"]
    states = [r["data"]["to"] for r in records if r.get("what") == "state"]
    assert states[-3:] == ["HOVER", "LAND", "DONE"]
