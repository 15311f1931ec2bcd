"""The dashboard's own process, started by :class:`~groundstation.view.process.ViewProcess`:
``python -m groundstation.view.server_process CONTROL_FD FRAMES_FD MEMORY_FD``.

It reads its configuration (one JSON line) from the control socket, imports what it needs, then
lowers its own priority (before it starts any thread: they all inherit it), serves a :class:`~groundstation.view.model.FlightView`
with :class:`~groundstation.view.server.ViewServer`, and feeds the view from the flight folder's
``flight.jsonl`` (read as it grows) and from the frames the flight's process copies into the shared
memory when asked. Its counters go back about once a second. It ends when told to, or when the
flight's process goes away (the control socket closes), and sends its counters back a last time.
"""

from __future__ import annotations

import json
import logging
import math
import mmap
import os
import pathlib
import socket
import sys
import threading
import time

TAIL_PERIOD_S = 0.05     # flight.jsonl is looked at this often (the page updates 10 times a second)
REPORT_PERIOD_S = 1.0    # the counters go back to the flight's process this often (ViewProcess.counters)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        control_fd, frames_fd, memory_fd = (int(a) for a in argv[:3])
        control = socket.socket(fileno=control_fd)
        frames = socket.socket(fileno=frames_fd)
    except (ValueError, OSError) as exc:
        print(f"groundstation.view.server_process: error: started without its sockets ({exc}); "
              "it is started by the ground station (groundstation.view.ViewProcess)", file=sys.stderr)
        return 2
    reader = control.makefile("r", encoding="utf-8")
    try:
        config = json.loads(reader.readline() or "null")
        if not isinstance(config, dict):
            return 2
        logging.basicConfig(level=logging.WARNING, format="dashboard process: %(levelname)s: %(message)s")
        from . import server  # noqa: F401 - aiohttp and OpenCV imported at the flight's priority: a quick start
        from .process import SHARED_BYTES

        _lower_priority(int(config.get("nice", 10)))   # before any thread starts: they all inherit it

        memory = mmap.mmap(memory_fd, SHARED_BYTES)
        os.close(memory_fd)
        return _serve(config, control, reader, frames, memory)
    except (OSError, ValueError) as exc:
        print(f"dashboard process: error: {exc}", file=sys.stderr)
        return 1
    finally:
        reader.close()
        control.close()
        frames.close()


def _serve(config, control, reader, frames, memory) -> int:
    from ..errors import GroundStationError
    from .model import FlightView
    from .process import FRAME_HEADER, NONE, READY, REQUEST, read_frame
    from .server import ViewServer

    send_lock = threading.Lock()

    def send(obj) -> None:
        try:
            with send_lock:
                control.sendall((json.dumps(obj) + "\n").encode())
        except OSError:
            pass    # the flight's process is gone: the main loop ends on its own

    state = {"seq": 0, "outstanding": False, "clock": None}
    rate = float(config.get("rate") or 1.0)

    def clock() -> float:
        pair = state["clock"]    # (mission s, monotonic s) of the newest frame's copy
        if pair is not None:
            return pair[0] + (time.monotonic() - pair[1]) * rate
        return view.t or 0.0

    folder = pathlib.Path(config["folder"])
    view = FlightView(folder=folder, clock=clock, mode="live")
    view.on_command = lambda name: send({"command": name})
    view.want_frames = lambda on: send({"want_frames": on})
    view.set_video_latency(float(config.get("video_latency_s") or 0.0))

    def frame_source():
        """The newest frame copied for this process (key, image, capture), or None: then one more
        is asked for (a browser is ready for it)."""
        seq = FRAME_HEADER.unpack_from(memory, 0)[0]
        if seq and seq % 2 == 0 and seq != state["seq"]:
            got = read_frame(memory)
            if got is not None:
                state["seq"] = got[0]
                if got[3] is not None:
                    state["clock"] = (got[3], got[4])
                return got[0], got[1], got[2]
        if not state["outstanding"]:
            state["outstanding"] = True
            try:
                frames.send(REQUEST)
            except OSError:
                pass
        return None

    view.frame_source = frame_source
    server = ViewServer(view, host=config.get("host", "127.0.0.1"), port=int(config.get("port", 0)),
                        token=config.get("token"))
    server.on_quiet = lambda quiet: send({"quiet": quiet})
    try:
        server.start()
    except (GroundStationError, ValueError) as exc:
        send({"error": str(exc)})
        return 1
    send({"started": server.port})
    stopping = threading.Event()

    def frames_replies() -> None:
        while not stopping.is_set():
            try:
                data = frames.recv(64)
            except OSError:
                return
            if not data:
                return
            if READY in data or NONE in data:
                state["outstanding"] = False
                listener = view.frame_listener
                if listener is not None:
                    listener()    # wakes the server's video pump at once

    def report() -> None:
        send({"counters": _counters(server, view)})

    threads = [threading.Thread(target=_tail, args=(folder / "flight.jsonl", view, stopping, report),
                                name="view-tail", daemon=True),
               threading.Thread(target=frames_replies, name="view-frame-replies", daemon=True)]
    for th in threads:
        th.start()
    try:
        for line in reader:
            try:
                msg = json.loads(line)
            except ValueError:
                continue
            if isinstance(msg, dict) and msg.get("stop"):
                break
    except OSError:
        pass
    finally:
        stopping.set()
        server.stop()
        send({"counters": _counters(server, view), "final": True})
        try:
            frames.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        for th in threads:
            th.join(2.0)
        memory.close()
    return 0


def _counters(server, view) -> dict:
    counters = {k: v for k, v in server.counters.items() if isinstance(v, (int, float)) and math.isfinite(v)}
    counters.update({f"view_{k}": v for k, v in view.counters.items()})
    return counters


def _tail(path: pathlib.Path, view, stopping: threading.Event, report=None) -> None:
    """Feed ``view`` every record of ``path`` as it is written (whole lines only); ``report()``
    about every ``REPORT_PERIOD_S``."""
    f = None
    rest = b""
    next_report = time.monotonic() + REPORT_PERIOD_S
    try:
        while not stopping.wait(TAIL_PERIOD_S):
            if report is not None and time.monotonic() >= next_report:
                next_report += REPORT_PERIOD_S
                report()
            if f is None:
                try:
                    f = open(path, "rb")
                except OSError:
                    continue    # not written yet
            data = f.read()
            if not data:
                continue
            lines = (rest + data).split(b"\n")
            rest = lines.pop()
            for line in lines:
                try:
                    rec = json.loads(line)
                except ValueError:
                    view.counters["bad_records"] += 1
                    continue
                if isinstance(rec, dict):
                    view.record(rec)
    finally:
        if f is not None:
            f.close()


def _lower_priority(nice: int) -> None:
    """Nicer by ``nice`` (before any thread starts: they all inherit it); not allowed: as it is."""
    try:
        os.nice(max(0, min(19, nice)))
    except (AttributeError, OSError):
        pass


if __name__ == "__main__":
    sys.exit(main())
