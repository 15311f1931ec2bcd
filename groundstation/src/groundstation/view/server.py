"""The operator's web server: aiohttp on its own thread and event loop, apart from the flight.

One page (``/``, its script and style from the package: the field laptop is offline), one WebSocket
(``/ws``) per browser, the trigger frames and the decision's picture as JPEG (``/picture/<slot>``),
and two small JSON endpoints (``/api/state``, ``POST /api/command``) for scripts.

Over the WebSocket the server sends the page's state as JSON 10 times a second (only when it
changed, and then only the parts that changed: ``"delta": true``) and the video as binary
messages, one JPEG each. A frame is encoded once, only when a browser is connected, and sent to a
browser only after it acknowledged the previous one (``{"type": "ack"}``): at most one frame in
flight per browser. A slow browser misses frames; nothing queues up for it, and its state updates
are skipped while its socket's buffer is full. A page whose tab is hidden says so
(``{"type": "video", "on": false}``) and gets no video until it is shown again.

What the page costs the flight is kept small (docs/benchmarks/dashboard.md): for a live flight
this server runs in a process of its own (:class:`~groundstation.view.process.ViewProcess`; on a
thread of the flight's process its work held the interpreter's lock the runner needed), the video
goes at the drone's rate to a browser that keeps up, 320 pixels wide (what an operator needs to see
where the drone goes; the decoder's picture is taken as it is, never decoded again), fewer frames
while the flight's control loop comes late (a laptop short of CPU: ``VIDEO_BACKOFF``), and while the flight's vision works on a trigger's frame (from the
TRIGGER until its frame is analysed, and for frame 3 until the decision) the server sends
nothing: no video, no state, no pictures, and the page shows "vision at work" -- the video's
latency and the analysis of held video at each trigger, so that the frame's arrival and the
decision never share the CPU with the browser.

Security: on a loopback address anyone on this laptop can already fly the drone; elsewhere (a tablet
at the field, ``--view-address 0.0.0.0``) a random token is required (``?token=`` in the URL, or
``Authorization: Bearer``) for the page, the WebSocket, the pictures and every command; requests
without it are refused (403) and counted. WebSocket connections from another site's page (an
``Origin`` that is not this server) are refused too, so that a web page open in the operator's
browser cannot send commands to a local dashboard. A message the server cannot use (not JSON, an
unknown type or command, too big) changes nothing, is counted, and is answered with an error.
"""

from __future__ import annotations

import asyncio
import ipaddress
import json
import logging
import math
import secrets
import threading
import time
from importlib import resources
from urllib.parse import urlsplit

import cv2
import numpy as np
from aiohttp import WSMsgType, web

from ..checks import check_range
from ..errors import GroundStationError
from .cli import DEFAULT_PORT

log = logging.getLogger(__name__)

STATE_PERIOD_S = 0.1           # 10 state updates a second (the rate; most of a browser's cost is painting them)
VIDEO_FPS = 60.0               # a cap only: the AR.Drone sends 15 or 30 a second, all go to a browser that keeps up
VIDEO_WIDTH = 320              # video frames are scaled down to this width (pixels) before JPEG encoding
# While the flight's control loop comes late (FlightView.late_ticks: the laptop is short of CPU), the
# video backs off: each state period with new late ticks makes the interval between frames
# VIDEO_BACKOFF times longer (from the drone's 30 a second down to one every VIDEO_SLOWEST_S), each
# calm one VIDEO_RECOVERY times shorter again, back to the drone's rate: a laptop that keeps up
# gets every frame, a busy one fewer, never at the cost of the flight.
VIDEO_DRONE_INTERVAL_S = 1.0 / 30.0
VIDEO_BACKOFF = 1.5
VIDEO_RECOVERY = 1.05
VIDEO_SLOWEST_S = 0.25
VIDEO_CALM_S = 1.0             # no late tick for this long (wall s) before the video speeds up again
QUIET_POLL_S = 0.05            # while the vision works, the pumps look this often whether it is done
SERVER_NICE = 5                # the server's thread is this much nicer than the flight's (Linux: per thread)
POLL_PERIOD_S = 1.0            # link counters, full navdata
FRAME_POLL_S = 1.0 / 40        # a frame_source is looked at this often (the drone sends 15 or 30 a second)
JPEG_QUALITY = 75
MAX_MESSAGE_BYTES = 4096       # the page's messages are a few dozen bytes
MAX_BUFFERED_BYTES = 256 * 1024  # a browser whose socket holds more than this gets no state until it drains
PICTURE_CACHE = 16
PNG_END = b"IEND\xaeB`\x82"     # the last chunk of a PNG file: a picture without it is still being written

ASSETS = {"app.js": "application/javascript", "style.css": "text/css"}


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and ``localhost``."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def new_token() -> str:
    """A random token for a dashboard reachable from other machines."""
    return secrets.token_urlsafe(16)


def _asset(name: str) -> bytes:
    return resources.files(__package__).joinpath("static", name).read_bytes()


class _Client:
    __slots__ = ("ws", "transport", "awaiting_ack", "frame_seq", "state_version", "lock", "missed_seq", "video_on",
                 "sent_parts")

    def __init__(self, ws, transport):
        self.ws, self.transport = ws, transport
        self.awaiting_ack = False
        self.video_on = True       # False while the page's tab is hidden
        self.sent_parts: dict = {}  # the state's top-level parts as last sent (JSON text): deltas from these
        self.frame_seq = 0
        self.state_version = -1
        self.lock = asyncio.Lock()
        self.missed_seq = 0

    def buffered(self) -> int:
        try:
            return self.transport.get_write_buffer_size() if self.transport is not None else 0
        except Exception:  # noqa: BLE001 - a transport already gone holds nothing
            return 0


class ViewServer:
    """Serve a :class:`~groundstation.view.model.FlightView` to browsers.

    Parameters
    ----------
    view : FlightView
    host : str
        Address to listen on (127.0.0.1 by default; another address needs ``token``).
    port : int
        TCP port (0: any free port; see :attr:`port` after :meth:`start`).
    token : str, optional
        Required from every browser and script when set; :func:`new_token` makes one.
    player : ReplayPlayer, optional
        The replay's controls (play, pause, step, seek) come from the page to it.
    jpeg_quality : int
        Video and pictures, 1-100.
    state_period_s : float
        Seconds between state updates (0.01-1).
    video_fps : float
        At most this many video frames a second to each browser (1-60).
    video_width : int
        Video frames wider than this are scaled down to it (pixels, 80-1920) before encoding.
    """

    def __init__(self, view, *, host: str = "127.0.0.1", port: int = DEFAULT_PORT, token: str | None = None,
                 player=None, jpeg_quality: int = JPEG_QUALITY, state_period_s: float = STATE_PERIOD_S,
                 video_fps: float = VIDEO_FPS, video_width: int = VIDEO_WIDTH):
        if not isinstance(host, str) or not host:
            raise ValueError(f"host: {host!r} is not an address")
        check_range(port, "port", 0, 65535)
        if token is None and not is_loopback(host):
            raise ValueError(f"token: the dashboard on {host} is reachable from other machines: a token is required")
        if token is not None and (not isinstance(token, str) or len(token) < 8):
            raise ValueError("token: at least 8 characters")
        self.view = view
        self.host, self.port, self.token = host, int(port), token
        self.player = player
        self.jpeg_quality = int(check_range(jpeg_quality, "jpeg_quality", 1, 100))
        self.state_period = float(check_range(state_period_s, "state_period_s", 0.01, 1.0))
        self.video_period = 1.0 / float(check_range(video_fps, "video_fps", 1.0, 60.0))
        self.video_width = int(check_range(video_width, "video_width", 80, 1920))
        self.counters = {"connections": 0, "refused": 0, "bad_messages": 0, "frames_sent": 0, "frames_skipped": 0,
                         "frames_encoded": 0, "encode_s": 0.0, "states_sent": 0, "states_skipped": 0,
                         "commands": 0, "errors": 0, "quiet_s": 0.0, "quiet_windows": 0,
                         "video_backoffs": 0, "video_interval_s": 0.0}
        self.clients: set[_Client] = set()
        self._loop = None
        self._thread = None
        self._runner = None
        self._started = threading.Event()
        self._start_error = None
        self._frame_event = None
        self._stopping = None
        self._jpeg = (0, None)     # (frame seq, bytes)
        self._next_frame_at = 0.0  # monotonic time before which no new frame is encoded
        self._video_interval = 0.0  # > 0 while the video backs off for a busy laptop (s between frames)
        self._late_seen = 0         # the view's late_ticks at the last look
        self._late_at = 0.0         # monotonic time of the last backoff
        self._quiet = False        # the vision is at work: the pumps hold
        self.on_quiet = None       # on_quiet(working), on the server's thread, when that changes
        self._pictures: dict = {}  # (slot, version) -> bytes
        self._index = None

    # -- life --------------------------------------------------------------------------------------
    @property
    def url(self) -> str:
        """The page's address, with the token when there is one."""
        return page_url(self.host, self.port, self.token)

    def start(self, timeout: float = 10.0) -> "ViewServer":
        """Listen (on the server's own thread); ``GroundStationError`` when the port cannot be had."""
        self._index = _asset("index.html")
        self._thread = threading.Thread(target=self._serve, name="view-server", daemon=True)
        self._thread.start()
        if not self._started.wait(timeout):
            raise GroundStationError(f"the dashboard did not start within {timeout:g} s")
        if self._start_error is not None:
            raise GroundStationError(f"the dashboard cannot listen on {self.host}:{self.port}: {self._start_error}")
        log.info("view: dashboard listening on %s:%d%s", self.host, self.port,
                 " (token required)" if self.token else "")
        return self

    def stop(self, timeout: float = 5.0) -> None:
        """Close every browser's connection and the server; idempotent."""
        loop = self._loop
        if loop is None or self._thread is None:
            return
        if loop.is_running() and self._stopping is not None:
            loop.call_soon_threadsafe(self._stopping.set)
        self._thread.join(timeout)
        self._thread = None
        self.view.frame_listener = None

    def __enter__(self) -> "ViewServer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def _serve(self) -> None:
        _lower_priority()
        loop = asyncio.new_event_loop()
        self._loop = loop
        try:
            loop.run_until_complete(self._main())
        except Exception as exc:  # noqa: BLE001 - reported by start(), never into the flight
            if not self._started.is_set():
                self._start_error = exc
                self._started.set()
        finally:
            loop.close()

    async def _main(self) -> None:
        self._frame_event = asyncio.Event()
        self._stopping = asyncio.Event()
        app = web.Application(client_max_size=MAX_MESSAGE_BYTES * 4, middlewares=[self._guard])
        app.router.add_get("/", self._page)
        app.router.add_get("/static/{name}", self._static)
        app.router.add_get("/favicon.ico", self._no_icon)
        app.router.add_get("/ws", self._websocket)
        app.router.add_get("/picture/{slot}", self._picture)
        app.router.add_get("/api/state", self._state)
        app.router.add_post("/api/command", self._command_http)
        self._runner = web.AppRunner(app, handle_signals=False, access_log=None)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port, reuse_address=False)
        try:
            await site.start()
        except OSError as exc:
            await self._runner.cleanup()
            self._start_error = exc.strerror or str(exc)
            self._started.set()
            return
        sockets = site._server.sockets if site._server is not None else ()  # noqa: SLF001 - the bound port
        if sockets:
            self.port = sockets[0].getsockname()[1]
        self.view.frame_listener = self._on_frame
        self._started.set()
        tasks = [asyncio.ensure_future(self._video_pump()), asyncio.ensure_future(self._state_pump()),
                 asyncio.ensure_future(self._quiet_watch())]
        await self._stopping.wait()
        for task in tasks:
            task.cancel()
        for c in list(self.clients):
            await c.ws.close(code=1001, message=b"server stopping")
        await self._runner.cleanup()

    # -- guard ---------------------------------------------------------------------------------------
    def _authorised(self, request) -> bool:
        if self.token is None:
            return True
        given = request.query.get("token", "")
        auth = request.headers.get("Authorization", "")
        if auth.startswith("Bearer "):
            given = auth[7:]
        return secrets.compare_digest(given.encode(), self.token.encode())

    @web.middleware
    async def _guard(self, request, handler):
        try:
            public = request.path.startswith("/static/") or request.path == "/favicon.ico"
            if not public and not self._authorised(request):
                self.counters["refused"] += 1
                if self.counters["refused"] in (1, 10, 100) or self.counters["refused"] % 1000 == 0:
                    log.warning("view: refused %s %s from %s without the token (%d refused so far)",
                                request.method, request.path, request.remote, self.counters["refused"])
                return web.Response(status=403, text="refused: this dashboard needs its token (?token=...)\n")
            return await handler(request)
        except web.HTTPException:
            raise
        except (asyncio.CancelledError, ConnectionError):
            raise
        except Exception as exc:  # noqa: BLE001 - one bad request must not reach the flight or the log
            self.counters["errors"] += 1
            log.warning("view: request %s failed: %s: %s", request.path, type(exc).__name__, exc)
            return web.Response(status=500, text=f"dashboard error: {type(exc).__name__}\n")

    # -- plain requests ------------------------------------------------------------------------------
    async def _page(self, request):
        return web.Response(body=self._index, content_type="text/html", charset="utf-8",
                            headers={"Cache-Control": "no-store"})

    async def _no_icon(self, request):
        return web.Response(status=204)

    async def _static(self, request):
        name = request.match_info["name"]
        if name not in ASSETS:
            raise web.HTTPNotFound(text="no such file\n")
        return web.Response(body=_asset(name), content_type=ASSETS[name], charset="utf-8")

    async def _state(self, request):
        return web.json_response(self._snapshot(), dumps=_dumps)

    async def _picture(self, request):
        slot = request.match_info["slot"]
        if slot not in ("trigger1", "trigger2", "trigger3", "decision"):
            raise web.HTTPNotFound(text="no such picture\n")
        await self._vision_idle()
        data = self._picture_jpeg(slot)
        if data is None:
            raise web.HTTPNotFound(text="not there yet\n")
        return web.Response(body=data, content_type="image/jpeg", headers={"Cache-Control": "no-store"})

    async def _command_http(self, request):
        try:
            body = await request.json()
        except (ValueError, UnicodeDecodeError):
            self.counters["bad_messages"] += 1
            return web.json_response({"ok": False, "error": "not JSON"}, status=400)
        result = self._do_command(body if isinstance(body, dict) else {})
        return web.json_response(result, status=200 if result["ok"] else 400)

    # -- commands -----------------------------------------------------------------------------------
    def _do_command(self, msg: dict) -> dict:
        name = msg.get("command")
        if name == "emergency" and msg.get("confirm") is not True:
            self.counters["bad_messages"] += 1
            return {"type": "result", "ok": False, "command": name,
                    "error": "emergency cuts the motors: it needs \"confirm\": true"}
        try:
            text = self.view.command(name)
        except (ValueError, RuntimeError) as exc:
            self.counters["bad_messages"] += 1
            return {"type": "result", "ok": False, "command": str(name)[:40], "error": str(exc)}
        except Exception as exc:  # noqa: BLE001 - the flight refused it; say so
            self.counters["errors"] += 1
            log.warning("view: command %r failed: %s: %s", name, type(exc).__name__, exc)
            return {"type": "result", "ok": False, "command": name, "error": f"{type(exc).__name__}: {exc}"}
        self.counters["commands"] += 1
        return {"type": "result", "ok": True, "command": name, "text": text}

    # -- WebSocket ----------------------------------------------------------------------------------
    async def _websocket(self, request):
        origin = request.headers.get("Origin")
        if origin is not None and urlsplit(origin).netloc != request.host:
            self.counters["refused"] += 1
            return web.Response(status=403, text="refused: WebSocket from another site\n")
        ws = web.WebSocketResponse(max_msg_size=MAX_MESSAGE_BYTES, heartbeat=None, compress=False)
        await ws.prepare(request)
        client = _Client(ws, request.transport)
        self.clients.add(client)
        if len(self.clients) == 1:
            self._want_frames(True)
        self.counters["connections"] += 1
        try:
            await self._send_json(client, {"type": "hello", "mode": self.view.mode,
                                           "controls": self.view.on_command is not None,
                                           "replay": None if self.player is None else self.player.describe()})
            await self._send_state(client)
            if self._quiet:
                await self._send_json(client, {"type": "vision", "working": True})
            self._frame_event.set()
            async for msg in ws:
                if msg.type == WSMsgType.TEXT:
                    reply = self._on_message(client, msg.data)
                    if reply is not None:
                        await self._send_json(client, reply)
                elif msg.type == WSMsgType.BINARY:
                    self.counters["bad_messages"] += 1
                    await self._send_json(client, {"type": "result", "ok": False, "error": "binary messages mean nothing here"})
                elif msg.type == WSMsgType.ERROR:
                    # a message over MAX_MESSAGE_BYTES, or not WebSocket at all: aiohttp closes the connection
                    self.counters["bad_messages"] += 1
                    break
        except (ConnectionError, asyncio.CancelledError):
            pass
        finally:
            self.clients.discard(client)
            if not self.clients:
                self._want_frames(False)
        return ws

    def _want_frames(self, on: bool) -> None:
        if self.view.want_frames is not None:
            try:
                self.view.want_frames(on)
            except Exception:  # noqa: BLE001 - no video then, but the page goes on
                self.counters["errors"] += 1

    def _on_message(self, client: _Client, data: str):
        try:
            msg = json.loads(data)
        except ValueError:
            msg = None
        if not isinstance(msg, dict) or not isinstance(msg.get("type"), str):
            self.counters["bad_messages"] += 1
            return {"type": "result", "ok": False, "error": "not a JSON object with a type"}
        kind = msg["type"]
        if kind == "ack":
            client.awaiting_ack = False
            self._frame_event.set()   # a newer frame may be waiting for it (or be polled now)
            return None
        if kind == "video":
            client.video_on = msg.get("on") is not False
            self._frame_event.set()
            return None
        if kind == "command":
            return self._do_command(msg)
        if kind == "replay" and self.player is not None:
            try:
                self.player.control(msg.get("action"), msg.get("t"))
            except ValueError as exc:
                self.counters["bad_messages"] += 1
                return {"type": "result", "ok": False, "error": str(exc)}
            return {"type": "replay", **self.player.describe()}
        self.counters["bad_messages"] += 1
        return {"type": "result", "ok": False, "error": f"unknown message type {kind[:40]!r}"}

    async def _send_json(self, client: _Client, obj) -> None:
        await self._send(client, _dumps(obj), text=True)

    async def _send(self, client: _Client, data, *, text: bool) -> bool:
        if client.ws.closed:
            return False
        try:
            async with client.lock:
                if text:
                    await client.ws.send_str(data)
                else:
                    await client.ws.send_bytes(data)
            return True
        except (ConnectionError, RuntimeError):
            return False

    async def _send_state(self, client: _Client, parts: dict | None = None) -> None:
        """The state to ``client``: whole the first time, then only its top-level parts that changed
        since (``"delta": true``; the page merges them into what it has)."""
        if parts is None:
            parts = self._snapshot_parts()
        delta = bool(client.sent_parts)
        changed = [k for k, v in parts.items() if client.sent_parts.get(k) != v]
        client.sent_parts.update((k, parts[k]) for k in changed)
        text = ('{"type":"state","delta":' + ("true" if delta else "false") +
                "".join(f",{json.dumps(k)}:{parts[k]}" for k in changed) + "}")
        if await self._send(client, text, text=True):
            self.counters["states_sent"] += 1
        else:
            client.sent_parts.clear()   # not sent: the next one goes whole

    def _snapshot_parts(self) -> dict:
        return {k: _dumps(v) for k, v in self._snapshot().items()}

    def _snapshot(self) -> dict:
        snap = self.view.snapshot()
        if self.player is not None:
            snap["replay"] = self.player.describe()
        snap["server"] = {k: (round(v, 4) if isinstance(v, float) else v) for k, v in self.counters.items()}
        snap["server"]["clients"] = len(self.clients)
        return snap

    async def _state_pump(self) -> None:
        last_poll = 0.0
        while True:
            await asyncio.sleep(self.state_period)
            try:
                if self.player is not None:
                    self.player.advance()
                self._pace_video()
                if not self.clients or self._quiet:
                    continue
                now = time.monotonic()
                if now - last_poll >= POLL_PERIOD_S:
                    last_poll = now
                    self.view.poll()
                version = self.view.version
                parts = None
                for c in list(self.clients):
                    if c.state_version == version and self.player is None:
                        continue
                    if c.buffered() > MAX_BUFFERED_BYTES:
                        self.counters["states_skipped"] += 1
                        continue
                    if parts is None:
                        parts = self._snapshot_parts()
                    c.state_version = version
                    asyncio.ensure_future(self._send_state(c, parts))
            except asyncio.CancelledError:
                raise
            except Exception:  # noqa: BLE001 - a bad record must not stop the page's updates
                self.counters["errors"] += 1

    def _pace_video(self) -> None:
        """Back the video off while the flight's ticks come late; speed it up again once they do not."""
        late = getattr(self.view, "late_ticks", 0)
        now = time.monotonic()
        if late > self._late_seen:
            self._video_interval = min(VIDEO_SLOWEST_S, max(self._video_interval, VIDEO_DRONE_INTERVAL_S) * VIDEO_BACKOFF)
            self._late_at = now
            self.counters["video_backoffs"] += 1
        elif self._video_interval and now - self._late_at >= VIDEO_CALM_S:
            self._video_interval /= VIDEO_RECOVERY
            if self._video_interval <= VIDEO_DRONE_INTERVAL_S:
                self._video_interval = 0.0
        self._late_seen = late
        self.counters["video_interval_s"] = round(self._video_interval, 4)

    # -- the flight's vision first --------------------------------------------------------------------
    async def _quiet_watch(self) -> None:
        """Follow ``view.vision_working()``; tell the pages when the vision starts and stops."""
        started = None
        while True:
            await asyncio.sleep(QUIET_POLL_S)
            try:
                working = self.view.vision_working()
                if working == self._quiet:
                    continue
                self._quiet = working
                if self.on_quiet is not None:
                    self.on_quiet(working)
                if working:
                    started = time.monotonic()
                    self.counters["quiet_windows"] += 1
                else:
                    self.counters["quiet_s"] += time.monotonic() - started if started is not None else 0.0
                    self._frame_event.set()   # the newest frame at once
                payload = _dumps({"type": "vision", "working": working})
                for c in list(self.clients):
                    asyncio.ensure_future(self._send(c, payload, text=True))
            except asyncio.CancelledError:
                raise
            except Exception:  # noqa: BLE001 - the page's problem, never the flight's
                self.counters["errors"] += 1

    async def _vision_idle(self) -> None:
        """Return once the flight's vision is not at work (at once when it is not)."""
        while self._quiet or self.view.vision_working():
            await asyncio.sleep(QUIET_POLL_S)

    # -- video ---------------------------------------------------------------------------------------
    def _on_frame(self) -> None:
        """Called on the flight's video thread for every new frame: wake the pump when someone watches."""
        loop = self._loop
        if self.clients and loop is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(self._frame_event.set)
            except RuntimeError:
                pass   # the loop is closing

    def _encode(self, image) -> bytes | None:
        t0 = time.perf_counter()
        h, w = image.shape[:2]
        if w > self.video_width:   # OpenCV works without the GIL: the flight's threads go on meanwhile
            image = cv2.resize(image, (self.video_width, max(1, round(h * self.video_width / w))),
                               interpolation=cv2.INTER_AREA)
        ok, buf = cv2.imencode(".jpg", image, [int(cv2.IMWRITE_JPEG_QUALITY), self.jpeg_quality])
        self.counters["encode_s"] += time.perf_counter() - t0
        if not ok:
            return None
        self.counters["frames_encoded"] += 1
        return buf.tobytes()

    async def _video_pump(self) -> None:
        while True:
            if self._quiet:
                await self._vision_idle()
                continue
            wait = self._next_frame_at - time.monotonic()
            if wait > 0:   # at most video_fps frames a second, whatever the drone sends
                await asyncio.sleep(wait)
                continue
            if self.view.frame_source is not None and any(not c.awaiting_ack and c.video_on for c in self.clients):
                # polled: the newest frame only, taken on this thread, only while someone watches
                try:
                    self.view.poll_frame()
                except Exception:  # noqa: BLE001 - a frame that cannot be had is a frame not shown
                    self.counters["errors"] += 1
                try:
                    await asyncio.wait_for(self._frame_event.wait(), FRAME_POLL_S)
                except asyncio.TimeoutError:
                    pass
            else:
                await self._frame_event.wait()
            self._frame_event.clear()
            try:
                latest = self.view.latest_frame()
                if latest is None or not self.clients or self._quiet:
                    continue
                seq, image = latest[0], latest[1]
                ready = [c for c in self.clients
                         if not c.awaiting_ack and c.video_on and c.frame_seq < seq and not c.ws.closed]
                for c in self.clients:
                    if c.awaiting_ack and c.video_on and c.frame_seq < seq and c.missed_seq != seq:
                        c.missed_seq = seq   # counted once per frame a slow browser misses
                        self.counters["frames_skipped"] += 1
                if not ready:
                    continue
                if self._jpeg[0] != seq:
                    data = self._encode(image)
                    if data is None:
                        continue
                    self._jpeg = (seq, data)
                data = self._jpeg[1]
                self._next_frame_at = time.monotonic() + max(self.video_period, self._video_interval)
                for c in ready:
                    c.awaiting_ack, c.frame_seq = True, seq
                    self.counters["frames_sent"] += 1
                    asyncio.ensure_future(self._send(c, data, text=False))
            except asyncio.CancelledError:
                raise
            except Exception:  # noqa: BLE001 - a frame that cannot be encoded is a frame not shown
                self.counters["errors"] += 1

    def _picture_jpeg(self, slot: str):
        snap_version = None
        with self.view._lock:  # noqa: SLF001 - a consistent (file, version) pair
            p = self.view.pictures.get(slot)
            if p is not None:
                snap_version = p["version"]
        if snap_version is None:
            return None
        key = (slot, snap_version, self.view.cycle)
        if key in self._pictures:
            return self._pictures[key]
        path = self.view.picture_path(slot)
        try:
            raw = path.read_bytes() if path is not None else b""
        except OSError:
            return None
        if not raw.endswith(PNG_END):
            return None   # not there yet, or still being written (the page asks again with the next state)
        image = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR)
        if image is None:
            return None
        ok, buf = cv2.imencode(".jpg", image, [int(cv2.IMWRITE_JPEG_QUALITY), self.jpeg_quality])
        if not ok:
            return None
        if len(self._pictures) >= PICTURE_CACHE:
            self._pictures.clear()
        self._pictures[key] = buf.tobytes()
        return self._pictures[key]


def _dumps(obj) -> str:
    try:
        return json.dumps(obj, separators=(",", ":"), allow_nan=False, default=_default)
    except ValueError:   # a NaN somewhere: the browser's JSON.parse would refuse the whole message
        return json.dumps(_finite(obj), separators=(",", ":"), allow_nan=False, default=_default)


def _finite(value):
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def _default(value):
    if hasattr(value, "item"):
        return value.item()
    if isinstance(value, (set, tuple)):
        return list(value)
    return str(value)


def _lower_priority() -> None:
    """Make the calling thread ``SERVER_NICE`` nicer (Linux keeps a nice value per thread; elsewhere
    it would be the whole process's, so nothing is done)."""
    import os
    import sys

    if not sys.platform.startswith("linux"):
        return
    try:
        tid = threading.get_native_id()
        os.setpriority(os.PRIO_PROCESS, tid, min(19, os.getpriority(os.PRIO_PROCESS, tid) + SERVER_NICE))
    except (AttributeError, OSError):
        pass   # not allowed here: the server runs at the flight's priority


def page_url(host: str, port: int, token: str | None) -> str:
    """The dashboard's address for a browser: a wildcard ``host`` becomes this machine's address, an IPv6
    one goes in brackets, the token (when there is one) in the query."""
    if host in ("0.0.0.0", "::"):
        host = _this_host()
    if ":" in host:
        host = f"[{host}]"
    return f"http://{host}:{port}/" + (f"?token={token}" if token else "")


def _this_host() -> str:
    """An address of this machine other browsers can use (for the printed URL of 0.0.0.0)."""
    import socket

    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.connect(("192.0.2.1", 9))   # TEST-NET: nothing is sent, the route picks the interface
            return s.getsockname()[0]
    except OSError:
        return socket.gethostname()
