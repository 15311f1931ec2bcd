"""The simulated drone in a process of its own, driven like an in-process ``SimDrone``.

On a real flight the AR.Drone 2.0 is a machine of its own: its flight model, its camera, its encoder
share nothing with the ground station. In the rig the simulated drone (the flight model, the LIDAR's
ray casting, the H.264 encoder; the renderer is already a process of its own) runs as threads beside
the ground station's runner and vision, and takes the interpreter's lock from them. ``SimDroneProcess``
runs ``SimDrone`` in a spawned process instead, so that what the ground station's threads wait for is
what they would wait for on a real flight (``ClosedLoop(drone_process=True)``).

- The true pose (x, y, z, the LIDAR's true distance), which the runner logs every tick, is in shared
  memory under a sequence counter: reading it never waits for the other process.
- The faults (``stall_video``, ``drop_video_clients``, ``lose_navdata``, ``set_battery``,
  ``intrude_lidar``) and the read-outs (``events``, ``stats``, ``state``) are calls over a pipe,
  answered by the child's main thread.
"""

from __future__ import annotations

import multiprocessing
import threading
import time

from groundstation.errors import GroundStationError

START_TIMEOUT_S = 60.0    # spawn, imports, the GL context and the textures on a loaded machine
CALL_TIMEOUT_S = 10.0
POSE_PERIOD_S = 0.005     # the child's copy of the pose into shared memory (the runner reads at 25 Hz)
_CALLS = ("stall_video", "drop_video_clients", "lose_navdata", "set_battery", "intrude_lidar", "stats",
          "events", "state", "failure")
_NAN = float("nan")


class SimDroneProcess:
    """``SimDrone(**options)`` in a spawned process; ``start``/``stop`` and the faults as ``SimDrone``'s.

    Parameters
    ----------
    **options
        ``SimConfig`` fields, as ``SimDrone`` takes them (``address``, ``scenario``, ``latency_ms``, ...).
    """

    def __init__(self, **options):
        self.options = dict(options)
        ctx = multiprocessing.get_context("spawn")
        self._ctx = ctx
        # seq, t, x, y, z, lidar_m (NaN: none yet); seq odd while the child writes
        self._pose = ctx.RawArray("d", 6)
        self._conn = None
        self._proc = None
        self._lock = threading.Lock()
        self.start_event: dict | None = None

    # -- life ------------------------------------------------------------------------------------
    def start(self) -> "SimDroneProcess":
        if self._proc is not None:
            return self
        parent, child = self._ctx.Pipe()
        self._proc = self._ctx.Process(target=_serve, args=(self.options, child, self._pose),
                                       name="ardrone-sim", daemon=True)
        self._proc.start()
        child.close()
        self._conn = parent
        if not parent.poll(START_TIMEOUT_S):
            self._kill()
            raise GroundStationError(f"simulated drone: its process did not start within {START_TIMEOUT_S:.0f} s")
        try:
            kind, value = parent.recv()
        except (EOFError, OSError):
            kind, value = "error", f"its process ended at start (exit code {self._proc.exitcode})"
        if kind != "started":
            self._kill()
            raise GroundStationError(f"simulated drone: {value}")
        self.start_event = value
        return self

    def stop(self) -> None:
        """Stop the simulator and its process; safe to call twice."""
        if self._proc is None:
            return
        try:
            self._call("stop")
        except GroundStationError:
            pass
        self._proc.join(10.0)
        self._kill()

    def _kill(self) -> None:
        if self._proc is not None and self._proc.is_alive():
            self._proc.kill()
            self._proc.join(5.0)
        if self._conn is not None:
            self._conn.close()
        self._proc = self._conn = None

    def __enter__(self) -> "SimDroneProcess":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- the pose, without waiting -----------------------------------------------------------------
    def pose(self) -> tuple[float, float, float, float | None]:
        """``(x, y, z, lidar_m)`` now (the child copies them every few ms); ``lidar_m`` None before the first."""
        p = self._pose
        for _ in range(1000):
            seq = p[0]
            values = p[2], p[3], p[4], p[5]
            if seq == p[0] and int(seq) % 2 == 0:
                break
        x, y, z, lidar = values
        return x, y, z, (None if lidar != lidar else lidar)

    @property
    def last_lidar_m(self) -> float | None:
        return self.pose()[3]

    # -- calls -------------------------------------------------------------------------------------
    def _call(self, name: str, *args):
        with self._lock:
            if self._conn is None:
                raise GroundStationError("simulated drone: not running")
            try:
                self._conn.send((name, args))
                if not self._conn.poll(CALL_TIMEOUT_S):
                    raise GroundStationError(f"simulated drone: no answer to {name} within {CALL_TIMEOUT_S:.0f} s")
                kind, value = self._conn.recv()
            except (EOFError, OSError, BrokenPipeError):
                raise GroundStationError(f"simulated drone: its process is gone ({name})") from None
        if kind == "ValueError":
            raise ValueError(value)
        if kind != "ok":
            raise GroundStationError(f"simulated drone: {name}: {value}")
        return value

    @property
    def state(self):
        return self._call("state")

    @property
    def events(self) -> list:
        return self._call("events")

    @property
    def failure(self) -> str | None:
        return self._call("failure")

    def stats(self) -> dict:
        return self._call("stats")

    def stall_video(self, on: bool = True) -> None:
        self._call("stall_video", on)

    def drop_video_clients(self) -> int:
        return self._call("drop_video_clients")

    def lose_navdata(self, on: bool = True) -> None:
        self._call("lose_navdata", on)

    def set_battery(self, pct: float) -> None:
        self._call("set_battery", pct)

    def intrude_lidar(self, distance_m: float | None) -> None:
        self._call("intrude_lidar", distance_m)


def _serve(options: dict, conn, pose) -> None:
    """The child: the simulator, a thread copying its pose into ``pose``, the calls on this thread."""
    from .sim import SimDrone

    started: dict = {}

    def on_event(event):
        if event.get("event") == "start":
            started.update(event)

    try:
        drone = SimDrone(on_event=on_event, **options).start()
    except Exception as exc:   # noqa: BLE001 -- whatever stops it starting is the parent's one line
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    done = threading.Event()

    def copy_pose():
        seq = 0.0
        while not done.wait(POSE_PERIOD_S):
            s = drone.state
            lidar = drone.last_lidar_m
            seq += 1.0
            pose[0] = seq              # odd: being written
            pose[1], pose[2], pose[3], pose[4] = float(drone.t), s.x, s.y, s.z
            pose[5] = _NAN if lidar is None else lidar
            seq += 1.0
            pose[0] = seq

    threading.Thread(target=copy_pose, name="ardrone-pose", daemon=True).start()
    time.sleep(2 * POSE_PERIOD_S)
    conn.send(("started", started))
    try:
        while True:
            try:
                name, args = conn.recv()
            except (EOFError, OSError):
                break          # the parent is gone: stop
            if name == "stop":
                break
            try:
                if name not in _CALLS:
                    raise GroundStationError(f"no such call: {name}")
                attr = getattr(drone, name)
                value = attr(*args) if callable(attr) else (list(attr) if name == "events" else attr)
                conn.send(("ok", value))
            except ValueError as exc:
                conn.send(("ValueError", str(exc)))
            except Exception as exc:   # noqa: BLE001 -- the parent gets it as one line
                conn.send(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        done.set()
        drone.stop()
        try:
            conn.send(("ok", None))
        except (OSError, BrokenPipeError):
            pass

