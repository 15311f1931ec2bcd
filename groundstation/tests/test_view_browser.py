"""The dashboard in a real headless browser (Debian's chromium driven by Playwright) against a flight
source shaped like the runner: records on its loop thread, video frames on another, operator commands
submitted back and acted on at the next tick. (The rig's real closed loop: hil_tests/tests/test_view_rig.py.)
"""

from __future__ import annotations

import asyncio
import json
import queue
import threading
import time

import aiohttp
import cv2
import numpy as np
import pytest

from groundstation.mission.flightlog import FlightLog
from groundstation.mission.events import Operator
from groundstation.view import FlightView, ReplayPlayer, ViewServer, attach

CHROMIUM = "/usr/bin/chromium"
WAIT_MS = 20000
PERIOD_S = 0.04          # the runner's 25 Hz
FRAME_PERIOD_S = 1 / 15  # the drone's video
CONFIG = {"name": "CONFIG", "time_ms": 0, "threshold1_cm": 150, "threshold2_cm": 135, "threshold3_cm": 120,
          "hysteresis_cm": 3, "safety_cm": 60, "distance_rate_hz": 10, "seq": 2}
WORLD = {"start": [1.0, 0.0], "goal_x": 9.0, "boxes": [{"lo": [3.5, -0.4], "hi": [4.0, 0.4], "role": "frontal"},
                                                       {"lo": [3.5, 0.6], "hi": [4.0, 1.2], "role": "side"}]}


def picture(n: int, h: int = 360, w: int = 640) -> np.ndarray:
    """A video frame that is not blank and changes: bars moving with ``n``."""
    img = np.zeros((h, w, 3), np.uint8)
    img[:, :, 0] = np.linspace(40, 200, w, dtype=np.uint8)[None, :]
    x = (n * 7) % w
    cv2.rectangle(img, (x, 60), (x + 80, 300), (30, 200, 240), -1)
    cv2.putText(img, f"frame {n}", (20, 40), cv2.FONT_HERSHEY_SIMPLEX, 1.0, (255, 255, 255), 2)
    return img


class FakeFlight:
    """A flight source with the runner's contract (``subscribe``, ``submit``, ``now``):
    a short scripted mission (take-off, cruise at 0.5 m/s toward an obstacle 2.5 m ahead, the three
    TRIGGERs, brake, the decision with its pictures, sidestep, pass, cruise on) written to a real
    flight folder, and the operator's hover/land/emergency acted on at the next tick."""

    def __init__(self, folder):
        self.folder = folder
        self.log = FlightLog(folder)
        self.subscribers, self.frame_subscribers = [], []
        self.inbox: queue.Queue = queue.Queue()
        self.state = "PREFLIGHT"
        self.ticks = 0
        self.callback_errors = []
        self.tick_gaps = []
        self.x = self.y = 0.0
        self.alt = 0.0
        self.seq = 10
        self._stop = threading.Event()
        self._threads = []
        self.t0 = time.monotonic()

    # -- the runner's contract (groundstation.mission.runner.Runner) --
    def subscribe(self, on_record=None, *, on_frame=None):
        if on_record is not None:
            self.subscribers.append(on_record)
        if on_frame is not None:
            self.frame_subscribers.append(on_frame)

        def unsubscribe():
            for subs, fn in ((self.subscribers, on_record), (self.frame_subscribers, on_frame)):
                if fn is not None and fn in subs:
                    subs.remove(fn)

        return unsubscribe

    def submit(self, event):
        self.inbox.put(event)

    def now(self):
        return time.monotonic() - self.t0

    # -- running --
    def start(self):
        for target in (self._loop, self._video):
            th = threading.Thread(target=target, daemon=True)
            th.start()
            self._threads.append(th)
        return self

    def stop(self):
        self._stop.set()
        for th in self._threads:
            th.join(2.0)
        self.log.close()

    def _write(self, kind, t, **fields):
        self.log.write(kind, t, **fields)
        rec = {"t": t, "kind": kind, **fields}
        for cb in self.subscribers:
            try:
                cb(rec)
            except Exception as exc:  # noqa: BLE001 - recorded: the test fails on any
                self.callback_errors.append(repr(exc))

    def _nano(self, t, **message):
        self.seq = (self.seq + 1) % 256
        self._write("in", t, event="NanoMessage", message={**message, "seq": self.seq})

    def _go(self, t, new, why):
        self._write("log", t, what="state", text=f"{self.state} -> {new}: {why}",
                    data={"from": self.state, "to": new, "why": why, "x": self.x, "y": self.y})
        self.state, self.since = new, t

    def _video(self):
        n = 0
        while not self._stop.wait(FRAME_PERIOD_S):
            n += 1
            img = picture(n)
            for cb in list(self.frame_subscribers):
                try:
                    cb(img, self.now() - 0.1)
                except Exception as exc:  # noqa: BLE001
                    self.callback_errors.append(repr(exc))

    def _loop(self):
        self._write("header", None, program="groundstation", where="simulation", scenario="fake", time_scale=1.0,
                    config={"goal_m": 8.0, "lidar_offset_m": 0.15}, world=WORLD)
        self._nano(0.0, **CONFIG)
        triggered, vx, vy = [], 0.0, 0.0
        last = None
        self.since = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if last is not None:
                self.tick_gaps.append(now - last)
            last = now
            t = now - self.t0
            self.ticks += 1
            while not self.inbox.empty():
                command = self.inbox.get().command
                self._write("in", t, event="Operator", command=command)
                refused = self.state in ("LAND", "DONE", "EMERGENCY")   # the mission's answer, as it logs it
                answer = "refused" if refused else "accepted"
                self._write("log", t, what="operator", text=f"operator: {command}: {answer}",
                            data={"command": command, "outcome": answer,
                                  "why": f"{self.state.lower()}: not obeyed" if refused else "", "state": self.state})
                if not refused:
                    new = {"hover": "HOVER", "land": "LAND", "emergency": "EMERGENCY"}[command]
                    self._go(t, new, f"operator: {command}")
                    vx = vy = 0.0
            s, el = self.state, t - self.since
            if s == "PREFLIGHT":
                self._go(t, "TAKEOFF", "preflight passed")
            elif s == "TAKEOFF":
                self.alt = min(1.0, el * 3)
                if el > 0.3:
                    self._go(t, "CRUISE", "airborne at 1.00 m")
                    vx = 0.5
            elif s == "BRAKE" and el > 0.3:
                self._go(t, "DECIDE", "stopped")
                self._decide(t)
                self._go(t, "SIDESTEP", "avoid to the right")
                vx, vy = 0.0, -0.4
            elif s == "SIDESTEP" and el > 1.0:
                self._go(t, "PASS", "lane clear")
                vx, vy = 0.5, 0.0
            elif s == "PASS" and el > 1.0:
                self._go(t, "CRUISE", "past the obstacle")
                vx = 0.1
            elif s == "LAND":
                self.alt = max(0.0, self.alt - PERIOD_S)
                if self.alt == 0.0:
                    self._go(t, "DONE", "landed")
            self.x += vx * PERIOD_S
            self.y += vy * PERIOD_S
            if self.ticks % 4 == 0:   # DISTANCE at ~6 Hz
                cm = int(250 - 100 * self.x) if self.y > -0.3 else 600
                self._nano(t, name="DISTANCE", time_ms=int(t * 1000), distance_cm=max(cm, 30), raw_cm=cm, signal=90, flags=1)
                for i, th in enumerate((150, 135, 120), 1):
                    if cm <= th and i not in triggered and self.state == "CRUISE":
                        triggered.append(i)
                        self._nano(t, name="TRIGGER", time_ms=int(t * 1000), index=i, threshold_cm=th, measured_cm=cm)
                        self._write("log", t, what="trigger", text=f"TRIGGER {i} at {cm} cm", data={
                            "index": i, "measured_cm": cm, "threshold_cm": th, "x": self.x, "y": self.y, "cycle": 1})
                        cv2.imwrite(str(self.folder / f"trigger{i}.png"), picture(1000 + i))
                        self._write("frame", t, cycle=1, index=i, file=f"trigger{i}.png", frame_number=100 + i,
                                    measured_cm=cm, error_ms=3.0)
                        if i == 3:
                            self._go(t, "BRAKE", "third trigger")
                            vx = 0.0
            if self.ticks % 3 == 0:
                self._write("in", t, event="NavSample", sequence=self.ticks, control="FLYING" if self.alt else "LANDED",
                            battery_pct=88.0, altitude_m=self.alt, vx=vx, vy=-vy, psi_deg=0.0)
            self._write("truth", t, pose={"x": 1.0 + self.x + 0.01, "y": self.y - 0.01, "z": self.alt})
            self._write("in", t, event="Tick", video_frames=self.ticks, video_age=0.05)
            self._stop.wait(max(0.0, PERIOD_S - (time.monotonic() - now)))

    def _decide(self, t):
        img = picture(2000)
        cv2.arrowedLine(img, (320, 340), (560, 120), (0, 255, 255), 4)
        cv2.imwrite(str(self.folder / "decision.png"), img)
        self._write("decision", t, cycle=1, side="right", bearing_deg=-28.6, confidence=1.0,
                    reason="right section is a free region", timings_ms={"after_frame3": 140.0},
                    counts={"obstacle": 40, "free": 30})


# --- fixtures ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM)
        yield b
        b.close()


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    folder = tmp_path_factory.mktemp("live") / "flight"
    flight = FakeFlight(folder)
    view = attach(FlightView(folder=folder), flight)
    server = ViewServer(view, port=0).start()
    flight.start()
    yield flight, view, server
    server.stop()
    flight.stop()


@pytest.fixture
def page(browser):
    pg = browser.new_page(viewport={"width": 1700, "height": 1100})
    errors = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    yield pg
    pg.close()
    assert errors == [], errors


def not_blank(png: bytes) -> float:
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    return float(img.std())


def run_async(coro):
    """Run ``coro`` to completion on a thread of its own (Playwright's sync API holds this thread's loop)."""
    out = {}

    def target():
        try:
            out["value"] = asyncio.run(coro)
        except BaseException as exc:  # noqa: BLE001 - re-raised in the test's thread
            out["error"] = exc

    th = threading.Thread(target=target)
    th.start()
    th.join(60)
    if "error" in out:
        raise out["error"]
    return out["value"]


async def raw_ws(url, script):
    """Open a WebSocket like a (misbehaving) browser and run ``script(ws)``."""
    async with aiohttp.ClientSession() as s:
        async with s.ws_connect(url) as ws:
            return await script(ws)


def ws_url(server, token=None):
    return f"ws://127.0.0.1:{server.port}/ws" + (f"?token={token}" if token else "")


# --- live flight -------------------------------------------------------------------------------------------
def test_page_shows_video_plot_states_and_decision_as_they_happen(live, page):
    flight, view, server = live
    page.goto(server.url)
    page.wait_for_function("window.dashboard.connected && window.dashboard.frames > 3", timeout=WAIT_MS)
    page.wait_for_function("document.getElementById('lidar-plot').dataset.points > 3", timeout=WAIT_MS)
    # the states come one by one, as the mission goes through them
    page.wait_for_function("document.getElementById('state-name').textContent === 'CRUISE'", timeout=WAIT_MS)
    page.wait_for_function("document.querySelectorAll('#history li[data-state=SIDESTEP]').length === 1",
                           timeout=WAIT_MS)
    history = page.eval_on_selector_all("#history li", "els => els.map(e => e.dataset.state)")
    assert history[:5] == ["TAKEOFF", "CRUISE", "BRAKE", "DECIDE", "SIDESTEP"]
    assert page.text_content("#decision-side").startswith("RIGHT")
    page.wait_for_function("['trigger1','trigger2','trigger3','decision'].every("
                           "s => document.getElementById('pic-' + s).naturalWidth === 640)", timeout=WAIT_MS)
    assert "TRIGGER 3" in page.text_content("#cap-trigger3")
    assert page.text_content("#nav-battery") == "88 %"
    # and on the screenshot: the video, the plot, the top view and the decision's picture are drawn
    for sel in ("#video", "#lidar-plot", "#top-view", "#pic-decision", "#pic-trigger1"):
        assert not_blank(page.locator(sel).screenshot()) > 8.0, sel
    # video frames keep coming (one in flight at a time, each acknowledged)
    n = page.evaluate("window.dashboard.frames")
    page.wait_for_function(f"window.dashboard.frames > {n + 5}", timeout=WAIT_MS)
    assert flight.callback_errors == [] and view.counters["bad_records"] == 0
    assert len(flight.frame_subscribers) == 1      # subscribed to the video while a browser watches


def test_a_slow_browser_gets_one_frame_at_a_time_and_the_flight_does_not_notice(live):
    flight, view, server = live
    ticks, skipped = flight.ticks, server.counters["frames_skipped"]

    async def never_ack(ws):
        frames = texts = 0
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            try:
                msg = await ws.receive(timeout=0.2)
            except asyncio.TimeoutError:
                continue
            if msg.type == aiohttp.WSMsgType.BINARY:
                frames += 1
            elif msg.type == aiohttp.WSMsgType.TEXT:
                texts += 1
        return frames, texts

    frames, texts = run_async(raw_ws(ws_url(server), never_ack))
    assert frames == 1            # never acknowledged: never a second one, nothing queued
    assert texts >= 3             # the state still comes
    assert server.counters["frames_skipped"] > skipped
    assert flight.ticks > ticks and flight.callback_errors == []


def test_bad_websocket_messages_change_nothing_and_are_counted(live):
    flight, view, server = live
    bad0, commands0, state0 = server.counters["bad_messages"], view.counters["commands"], flight.state

    async def misbehave(ws):
        replies = []
        for text in ("not json", "[1, 2]", '{"type": "fly"}', '{"type": "command", "command": "takeoff"}',
                     '{"type": "command", "command": "emergency"}', '{"type": "replay", "action": "play"}',
                     json.dumps({"type": "command", "command": "LAND"})):
            await ws.send_str(text)
        await ws.send_bytes(b"\x00\x01")
        while len(replies) < 8:
            msg = await ws.receive(timeout=5)
            if msg.type == aiohttp.WSMsgType.TEXT and json.loads(msg.data)["type"] == "result":
                replies.append(json.loads(msg.data))
        await ws.send_str("x" * 100_000)    # far over the limit: the server drops this connection
        msg = await ws.receive(timeout=5)
        while msg.type in (aiohttp.WSMsgType.TEXT, aiohttp.WSMsgType.BINARY):
            msg = await ws.receive(timeout=5)
        return replies, msg.type

    replies, last = run_async(raw_ws(ws_url(server), misbehave))
    assert all(not r["ok"] for r in replies) and len(replies) == 8
    assert last in (aiohttp.WSMsgType.CLOSE, aiohttp.WSMsgType.CLOSED, aiohttp.WSMsgType.CLOSING)
    deadline = time.monotonic() + 5   # the server counts the oversized one as it closes, after the client saw it
    while server.counters["bad_messages"] < bad0 + 9 and time.monotonic() < deadline:
        time.sleep(0.02)
    assert server.counters["bad_messages"] == bad0 + 9
    assert view.counters["commands"] == commands0 and flight.state == state0
    assert flight.callback_errors == []


def test_a_browser_that_disconnects_changes_nothing(live, browser):
    flight, view, server = live
    for _ in range(2):
        pg = browser.new_page()
        pg.goto(server.url)
        pg.wait_for_function("window.dashboard.frames > 1", timeout=WAIT_MS)
        pg.close()      # mid-stream, a frame likely in flight
    ticks = flight.ticks
    deadline = time.monotonic() + 5
    while server.clients and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not server.clients
    assert flight.frame_subscribers == []          # nobody watches: no frame is converted for the view
    time.sleep(0.3)
    assert flight.ticks > ticks and flight.callback_errors == []
    assert server.counters["errors"] == 0


def test_hover_and_land_buttons_reach_the_mission(live, page):
    flight, view, server = live
    page.goto(server.url)
    page.wait_for_function("window.dashboard.connected && !document.getElementById('btn-hover').disabled",
                           timeout=WAIT_MS)
    page.wait_for_function("document.querySelectorAll('#history li[data-state=SIDESTEP]').length === 1",
                           timeout=WAIT_MS)
    # EMERGENCY asks first; cancelling sends nothing
    page.click("#btn-emergency")
    assert page.is_visible("#confirm")
    page.click("#confirm-no")
    assert not page.is_visible("#confirm")
    page.click("#btn-hover")
    page.wait_for_function("document.getElementById('state-name').textContent === 'HOVER'", timeout=WAIT_MS)
    assert "operator: hover" in page.text_content("#state-why")
    page.wait_for_function("document.getElementById('command-result').dataset.outcome === 'accepted'",
                           timeout=WAIT_MS)
    assert page.text_content("#command-result") == "HOVER  accepted"
    page.click("#btn-land")
    page.wait_for_function("document.getElementById('state-name').textContent === 'DONE'", timeout=WAIT_MS)
    logged = [json.loads(line) for line in (flight.folder / "flight.jsonl").read_text().splitlines()]
    assert [r["command"] for r in logged if r.get("event") == "Operator"] == ["hover", "land"]
    assert page.text_content("#operator").count("HOVER") == 1


def test_emergency_needs_its_confirmation(browser, tmp_path):
    got = []
    view = FlightView(on_command=got.append)
    with ViewServer(view, port=0) as server:
        pg = browser.new_page()
        pg.goto(server.url)
        pg.wait_for_function("window.dashboard.connected && !document.getElementById('btn-emergency').disabled",
                             timeout=WAIT_MS)
        pg.click("#btn-emergency")
        pg.click("#confirm-yes")
        pg.wait_for_function("window.dashboard.results.length === 1", timeout=WAIT_MS)
        pg.close()
    assert got == ["emergency"]


def test_a_refused_command_shows_as_refused_in_the_list_and_under_the_button(browser):
    why = "landing: HOVER is not obeyed once the drone lands"
    view = FlightView()

    def mission_in_land(name):   # what the runner's records say of a command the mission does not obey
        view.record({"t": 5.0, "kind": "in", "event": "Operator", "command": name})
        view.record({"t": 5.0, "kind": "log", "what": "operator", "text": f"operator: {name}: refused: {why}",
                     "data": {"command": name, "outcome": "refused", "why": why, "state": "LAND"}})

    view.on_command = mission_in_land
    view.record({"t": 1.0, "kind": "in", "event": "Operator", "command": "land"})   # an old log's: no answer
    with ViewServer(view, port=0) as server:
        pg = browser.new_page()
        pg.goto(server.url)
        pg.wait_for_function("window.dashboard.connected && !document.getElementById('btn-hover').disabled",
                             timeout=WAIT_MS)
        pg.click("#btn-hover")
        pg.wait_for_function("document.getElementById('command-result').dataset.outcome === 'refused'",
                             timeout=WAIT_MS)
        items = pg.eval_on_selector_all("#operator li", "els => els.map(e => [e.textContent, e.className, "
                                        "getComputedStyle(e).color])")
        result = pg.eval_on_selector("#command-result", "e => [e.textContent, getComputedStyle(e).color]")
        pg.close()
    assert [text for text, _, _ in items] == ["1.0  LAND", f"5.0  HOVER  refused: {why}"]
    assert items[1][1] == "refused" and items[1][2] != items[0][2]    # a refusal stands out
    assert result == [f"HOVER  refused: {why}", items[1][2]]


# --- security -------------------------------------------------------------------------------------------------
def test_without_the_token_everything_is_refused_and_counted(browser):
    got = []
    view = FlightView(on_command=got.append)
    token = "s3cret-token-for-the-test"
    with ViewServer(view, port=0, token=token) as server:
        base = f"http://127.0.0.1:{server.port}"

        async def requests():
            out = []
            async with aiohttp.ClientSession() as s:
                for method, path in (("GET", "/"), ("GET", "/api/state"), ("GET", "/picture/decision"),
                                     ("POST", "/api/command?token=wrong-token-xx"), ("GET", "/ws")):
                    async with s.request(method, base + path, json={"command": "land"}) as r:
                        out.append(r.status)
                try:
                    async with s.ws_connect(base + "/ws"):
                        out.append("opened")
                except aiohttp.WSServerHandshakeError as exc:
                    out.append(exc.status)
                # another site's page in the operator's browser, even with the token
                try:
                    async with s.ws_connect(base + f"/ws?token={token}", origin="http://evil.example"):
                        out.append("opened")
                except aiohttp.WSServerHandshakeError as exc:
                    out.append(exc.status)
                async with s.post(base + "/api/command", json={"command": "hover"},
                                  headers={"Authorization": f"Bearer {token}"}) as r:
                    out.append(r.status)
            return out

        assert run_async(requests()) == [403, 403, 403, 403, 403, 403, 403, 200]
        assert server.counters["refused"] == 7 and got == ["hover"]
        pg = browser.new_page()
        pg.goto(f"{base}/")
        assert "refused" in pg.content()
        pg.goto(server.url)              # the printed URL carries the token
        assert "token=" in server.url
        pg.wait_for_function("window.dashboard.connected && window.dashboard.states > 0", timeout=WAIT_MS)
        pg.click("#btn-land")
        pg.wait_for_function("window.dashboard.results.length === 1", timeout=WAIT_MS)
        pg.close()
    assert got == ["hover", "land"]


# --- replay ------------------------------------------------------------------------------------------------
def test_replay_steps_through_the_flight_folder(live, page):
    flight, _, _ = live
    deadline = time.monotonic() + 20
    while flight.state != "DONE" and time.monotonic() < deadline:   # after the LAND test, or on its own
        if flight.state not in ("LAND", "DONE") and "SIDESTEP" in _states(flight.folder):
            flight.submit(Operator(0.0, "land"))
        time.sleep(0.1)
    view = FlightView(folder=flight.folder, mode="replay")
    player = ReplayPlayer(flight.folder, view)
    with ViewServer(view, port=0, player=player) as server:
        page.goto(server.url)
        page.wait_for_function("window.dashboard.state !== null && window.dashboard.state.replay !== undefined", timeout=WAIT_MS)
        assert page.is_visible("#replay-bar") and page.is_disabled("#btn-land")
        assert page.text_content("#state-name") == "PREFLIGHT"     # the flight's first instant
        for want in ("TAKEOFF", "CRUISE", "BRAKE", "DECIDE"):
            page.click("#rp-next")
            page.wait_for_function(f"document.getElementById('state-name').textContent === '{want}'",
                                   timeout=WAIT_MS)
        page.wait_for_function("document.getElementById('pic-trigger3').naturalWidth === 640", timeout=WAIT_MS)
        page.wait_for_function("window.dashboard.frames > 0", timeout=WAIT_MS)   # the newest trigger frame
        # scrub to the end and back to the start
        page.eval_on_selector("#rp-scrub", "e => { e.value = 1000; e.dispatchEvent(new Event('change')); }")
        page.wait_for_function("document.getElementById('state-name').textContent === 'DONE'", timeout=WAIT_MS)
        page.eval_on_selector("#rp-scrub", "e => { e.value = 0; e.dispatchEvent(new Event('change')); }")
        page.wait_for_function("document.getElementById('state-name').textContent === 'PREFLIGHT'", timeout=WAIT_MS)
        page.click("#rp-play")
        page.wait_for_function("document.getElementById('state-name').textContent === 'CRUISE'", timeout=WAIT_MS)
        page.click("#rp-pause")
        page.wait_for_function("window.dashboard.state.replay.playing === false", timeout=WAIT_MS)


def _states(folder):
    return [json.loads(line).get("data", {}).get("to") for line in (folder / "flight.jsonl").read_text().splitlines()
            if '"state"' in line]


def test_while_the_vision_works_the_server_sends_nothing_and_a_hidden_page_gets_no_video(tmp_path):
    view = FlightView(folder=tmp_path)
    stop = threading.Event()

    def video():
        n = 0
        while not stop.wait(0.02):
            n += 1
            view.frame(picture(n))
            view.record({"t": n * 0.02, "kind": "in", "event": "Tick", "video_frames": n, "video_age": 0.0})

    feeder = threading.Thread(target=video, daemon=True)
    trigger = {"name": "TRIGGER", "time_ms": 5900, "index": 3, "threshold_cm": 120, "measured_cm": 120, "seq": 9}

    async def watch(ws):
        async def collect(seconds, ack=True):
            got = {"frames": [], "states": 0, "vision": [], "parts": []}
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                try:
                    msg = await ws.receive(timeout=0.05)
                except asyncio.TimeoutError:
                    continue
                if msg.type == aiohttp.WSMsgType.BINARY:
                    got["frames"].append(msg.data)
                    if ack:
                        await ws.send_str('{"type": "ack"}')
                elif msg.type == aiohttp.WSMsgType.TEXT:
                    m = json.loads(msg.data)
                    got["states"] += m["type"] == "state"
                    if m["type"] == "state":
                        got["parts"].append((m["delta"], set(m) - {"type", "delta"}))
                    if m["type"] == "vision":
                        got["vision"].append(m["working"])
            return got

        before = await collect(1.0)
        view.record({"t": 5.9, "kind": "in", "event": "NanoMessage", "message": trigger})
        await collect(0.2)   # the server notices within its poll period
        during = await collect(0.8)
        view.record({"t": 6.5, "kind": "decision", "cycle": 1, "side": "left", "timings_ms": {}})
        after = await collect(1.0)
        await ws.send_str('{"type": "video", "on": false}')
        await collect(0.2)
        hidden = await collect(0.6)
        return before, during, after, hidden

    with ViewServer(view, port=0) as server:
        feeder.start()
        try:
            before, during, after, hidden = run_async(raw_ws(ws_url(server), watch))
        finally:
            stop.set()
            feeder.join(2)
    # 50 frames a second come in; a browser that keeps up gets them at that rate (the cap is 60 a
    # second), each scaled to 320 pixels wide; more than the 10 a second of an earlier version
    assert len(before["frames"]) > 12 and before["states"] >= 5
    # the first state whole, then only what changed (the flight's description never does here)
    assert before["parts"][0][0] is False and {"flight", "lidar", "nav", "top"} <= before["parts"][0][1]
    assert all(delta and "flight" not in parts and "t" in parts for delta, parts in before["parts"][1:])
    assert cv2.imdecode(np.frombuffer(before["frames"][0], np.uint8), cv2.IMREAD_COLOR).shape == (180, 320, 3)
    assert during["frames"] == [] and during["states"] == 0     # nothing while the vision decides
    assert after["vision"] == [False] and len(after["frames"]) >= 5 and after["states"] >= 5
    assert hidden["frames"] == [] and hidden["states"] >= 3      # a hidden tab: state, no video
    assert server.counters["quiet_windows"] == 1 and server.counters["quiet_s"] > 0.7
