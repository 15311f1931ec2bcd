"""Ask the operating system to wake a latency-sensitive thread promptly (the runner's control loop).

On a laptop whose cores are all busy (a browser showing the dashboard, the vision, and in the rig the
simulators), a thread that sleeps between ticks waits for a core each time it wakes; that wait is
the tick jitter measured in docs/benchmarks/dashboard.md. Linux's EEVDF scheduler (6.6 on, custom
slices from 6.12) lets any thread ask for a shorter time slice without privileges: a waking thread
with a shorter slice gets an earlier deadline and preempts the thread on the core instead of waiting
for its slice to end. The runner uses about a millisecond of CPU per 40 ms tick, far below its fair
share, so asking costs the other threads nothing measurable. Elsewhere (another system, an older
kernel that refuses it) nothing changes and the caller is told so.

A core is not all a woken Python thread waits for: it also needs the interpreter's lock (GIL).
When another thread of the process runs Python without pause (in the rig the simulated drone's
LIDAR ray casting; on a laptop any busy thread), the woken runner asks it to let go and waits
``sys.getswitchinterval()`` (5 ms by default) before it is handed the lock, and waits again at
every write of a log line during its tick, since each write lets go of the lock. Measured in
docs/benchmarks/dashboard-ticks.md: with a browser drawing the dashboard on the same cores (a lock
holder preempted by it holds everyone up) the tick's own work took over 2 ms in 11-23 % of the
ticks against 5 % without, and the waits after the sleep grew too. :func:`shorten_switch_interval`
cuts each wait to about a millisecond; the runner also writes its log once per tick.

Where the system permits it (root, or CAP_SYS_NICE, or an RLIMIT_RTPRIO), :func:`ask_realtime`
puts the control loop's thread under SCHED_FIFO at a low real-time priority, the way ArduPilot's
Linux HAL and PX4's POSIX port run their loop threads: it then preempts every normal thread (a
browser's included) the moment its sleep ends, instead of waiting for a core. SCHED_RESET_ON_FORK
keeps the threads it starts (the Nano's commands) and any child process normal. The runner sleeps
between ticks and uses about a millisecond of each 40 ms; should its ticks run late several times
in a row (work that no longer fits the period), it gives the policy back (:func:`drop_realtime`)
rather than hold a core, and the kernel's real-time throttling (95 % of a core at most) is the
last guard. A real-time thread still waits for the interpreter's lock like any other, hence the
short switch interval beside it. Refused (a normal user on a laptop), the short slice stays.
"""

from __future__ import annotations

import ctypes
import os
import platform
import struct
import sys

from .checks import check_range

SHORT_SLICE_S = 0.0002   # 0.2 ms (Linux allows 0.1-100 ms; its default is 0.7 ms x (1 + log2 cores))
_SCHED_SETATTR = {"x86_64": 314, "aarch64": 274, "arm64": 274}
# struct sched_attr: size, policy, flags, nice, priority, runtime (the slice for SCHED_OTHER), deadline, period,
# util_min, util_max
_SCHED_ATTR = struct.Struct("<IIQiIQQQII")
_SCHED_OTHER = 0
# How long a thread that wants the interpreter's lock waits before the holder must hand it over.
# 1 ms: a tick's wait for the lock stays well under the 40 ms period's 5 % (2 ms); the cost, a
# switch every millisecond between threads that both run Python, is a few per cent of one thread
# at most and nothing while the other threads wait in C (decoder, OpenCV, sockets).
SWITCH_INTERVAL_S = 0.001
# SCHED_FIFO priority of the control loop: low among 1-99, as ArduPilot's Linux HAL gives its main
# loop 12 and its timer thread 15: above every normal thread, below the kernel's own real-time work.
REALTIME_PRIORITY = 10


def ask_short_slice(seconds: float = SHORT_SLICE_S) -> bool:
    """Ask for a time slice of ``seconds`` (0.0001-0.1) for the calling thread; True when granted.

    Its nice value and scheduling policy stay as they are (SCHED_OTHER only: a thread under another
    policy is left alone)."""
    seconds = float(check_range(seconds, "seconds", 0.0001, 0.1))
    number = _SCHED_SETATTR.get(platform.machine())
    if not sys.platform.startswith("linux") or number is None:
        return False
    try:
        if os.sched_getscheduler(0) != _SCHED_OTHER:
            return False
        libc = ctypes.CDLL(None, use_errno=True)
        attr = ctypes.create_string_buffer(_SCHED_ATTR.pack(
            _SCHED_ATTR.size, _SCHED_OTHER, 0, os.getpriority(os.PRIO_PROCESS, 0), 0, int(seconds * 1e9), 0, 0, 0, 0),
            _SCHED_ATTR.size)
        return libc.syscall(number, 0, attr, 0) == 0
    except (OSError, AttributeError):
        return False


def shorten_switch_interval(seconds: float = SWITCH_INTERVAL_S) -> float:
    """Make the interpreter hand its lock over to a waiting thread after ``seconds`` (0.0001-0.005)
    at most, for the whole process; returns the interval that was in force (to restore it).

    A longer interval already in force is shortened; a shorter one is kept."""
    seconds = float(check_range(seconds, "seconds", 0.0001, 0.005))
    previous = sys.getswitchinterval()
    if previous > seconds:
        sys.setswitchinterval(seconds)
    return previous


def ask_realtime(priority: int = REALTIME_PRIORITY) -> bool:
    """Put the calling thread under SCHED_FIFO at ``priority`` (1-99), its children reset to normal
    (SCHED_RESET_ON_FORK); True when granted, False when the system refuses it or has no such policy."""
    priority = int(check_range(priority, "priority", 1, 99))
    if not hasattr(os, "SCHED_FIFO") or not hasattr(os, "SCHED_RESET_ON_FORK"):
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(priority))
    except OSError:
        return False    # EPERM without the privilege; EINVAL where the policy is not offered
    return True


def drop_realtime() -> None:
    """Put the calling thread back under the normal policy (its nice value is kept)."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except OSError:
        pass    # going back to the normal policy is always permitted; nothing else to do if not
