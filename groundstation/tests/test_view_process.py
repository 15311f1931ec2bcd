"""The live dashboard in a process of its own (groundstation.view.ViewProcess), in Debian's headless
chromium: fed from the flight folder the flight writes, the video from the drone's frame buffer (or
pushed by the runner), the operator's buttons back to the flight; the flight does not notice the
process dying. (The flight source: test_view_browser.FakeFlight, the runner's contract.)
"""

from __future__ import annotations

import json
import time
import types
import urllib.error
import urllib.request

import pytest

from groundstation.drone.video import FrameBuffer
from groundstation.errors import GroundStationError
from groundstation.view import ViewProcess
from test_view_browser import CHROMIUM, FRAME_PERIOD_S, WAIT_MS, FakeFlight, not_blank, picture


class BufferedFlight(FakeFlight):
    """FakeFlight whose video goes into a drone's frame buffer, as the real drone client's does."""

    def __init__(self, folder):
        super().__init__(folder)
        self.drone = types.SimpleNamespace(video=FrameBuffer(), selector=None)

    def _video(self):
        n = 0
        while not self._stop.wait(FRAME_PERIOD_S):
            n += 1
            self.drone.video.append(types.SimpleNamespace(frame_number=n, timestamp_ms=n * 66, image=picture(n)))


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM)
        yield b
        b.close()


def test_the_page_follows_a_flight_served_from_its_own_process(browser, tmp_path):
    folder = tmp_path / "flight"
    flight = BufferedFlight(folder)
    with ViewProcess(flight, folder, port=0) as server:
        flight.start()
        try:
            assert server.alive and server.pid is not None
            page = browser.new_page(viewport={"width": 1700, "height": 1100})
            page.goto(server.url)
            page.wait_for_function("window.dashboard.connected && window.dashboard.frames > 3", timeout=WAIT_MS)
            page.wait_for_function("document.querySelectorAll('#history li[data-state=SIDESTEP]').length === 1",
                                   timeout=WAIT_MS)
            assert page.text_content("#decision-side").startswith("RIGHT")
            page.wait_for_function("document.getElementById('pic-decision').naturalWidth === 640", timeout=WAIT_MS)
            assert page.text_content("#nav-battery") == "88 %"
            for sel in ("#video", "#lidar-plot", "#top-view", "#pic-decision"):
                assert not_blank(page.locator(sel).screenshot()) > 8.0, sel
            page.click("#btn-hover")
            page.wait_for_function("document.getElementById('state-name').textContent === 'HOVER'",
                                   timeout=WAIT_MS)
            page.close()
        finally:
            flight.stop()
    logged = [json.loads(line) for line in (folder / "flight.jsonl").read_text().splitlines()]
    assert [r["command"] for r in logged if r.get("event") == "Operator"] == ["hover"]
    assert server.commands == 1 and server.published >= 3
    assert server.counters["frames_sent"] >= 3 and server.counters["view_bad_records"] == 0
    assert not server.alive and flight.callback_errors == []


def test_pushed_frames_and_a_dashboard_process_that_dies_leave_the_flight_alone(browser, tmp_path):
    folder = tmp_path / "flight"
    flight = FakeFlight(folder)     # no frame buffer: frames come through subscribe(on_frame=...)
    server = ViewProcess(flight, folder, port=0).start()
    flight.start()
    try:
        page = browser.new_page()
        page.goto(server.url)
        page.wait_for_function("window.dashboard.frames > 2", timeout=WAIT_MS)
        assert len(flight.frame_subscribers) == 1      # subscribed while a browser watches
        server._proc.kill()                             # noqa: SLF001 - the dashboard's process crashes
        server._proc.wait(10)                           # noqa: SLF001
        ticks = flight.ticks
        time.sleep(0.3)
        assert flight.ticks > ticks and flight.callback_errors == [] and not server.alive
        deadline = time.monotonic() + 5
        while flight.frame_subscribers and time.monotonic() < deadline:
            time.sleep(0.05)
        assert flight.frame_subscribers == []          # no frame is converted for a page that is gone
        page.close()
    finally:
        server.stop()
        flight.stop()


def test_a_busy_port_and_bad_arguments_are_one_clear_error(tmp_path):
    flight = FakeFlight(tmp_path / "flight")
    with ViewProcess(flight, flight.folder, port=0) as first:
        with pytest.raises(GroundStationError, match="in use"):
            ViewProcess(flight, flight.folder, port=first.port).start()
        with pytest.raises(urllib.error.HTTPError) as bad:   # the first one still serves: a bad command is refused
            urllib.request.urlopen(urllib.request.Request(first.url + "api/command", data=b'{"command": "fly"}',
                                                          method="POST"), timeout=10)
        bad.value.close()
        assert bad.value.code == 400
    flight.log.close()
    with pytest.raises(ValueError, match="token"):
        ViewProcess(flight, flight.folder, host="0.0.0.0")
    with pytest.raises(ValueError, match="runner"):
        ViewProcess(object(), flight.folder)


def test_the_command_lines_live_dashboard_is_its_own_process_with_the_token_off_loopback(tmp_path):
    import argparse
    import io

    from groundstation.view.cli import add_view_arguments, flight_view

    parser = argparse.ArgumentParser()
    add_view_arguments(parser)
    args = parser.parse_args(["--view", "0", "--view-address", "0.0.0.0"])
    flight = FakeFlight(tmp_path / "flight")
    out = io.StringIO()
    with flight_view(args, flight, flight.folder, out=out) as server:
        assert isinstance(server, ViewProcess) and server.alive and server.token
        assert f"?token={server.token}" in out.getvalue()
        with pytest.raises(urllib.error.HTTPError) as refused:      # without the token: refused
            urllib.request.urlopen(f"http://127.0.0.1:{server.port}/api/state", timeout=10)
        refused.value.close()
        assert refused.value.code == 403
        with urllib.request.urlopen(f"http://127.0.0.1:{server.port}/api/state?token={server.token}",
                                    timeout=10) as reply:
            assert json.load(reply)["mode"] == "live"
    assert not server.alive
    flight.log.close()
