"""groundstation.sched: the runner's short time slice and the interpreter's switch interval."""

from __future__ import annotations

import ctypes
import os
import platform
import struct
import sys
import threading

import pytest

from groundstation.sched import (SHORT_SLICE_S, SWITCH_INTERVAL_S, ask_realtime, ask_short_slice, drop_realtime,
                                 shorten_switch_interval)


def _slice_ns() -> int:
    """The calling thread's slice as the kernel reports it (sched_getattr)."""
    buf = ctypes.create_string_buffer(56)
    number = {"x86_64": 315, "aarch64": 275}[platform.machine()]
    assert ctypes.CDLL(None, use_errno=True).syscall(number, 0, buf, 56, 0) == 0
    return struct.unpack("<IIQiIQQQII", buf.raw)[5]


def test_the_calling_thread_gets_the_slice_it_asked_for_and_no_other_thread_does():
    out = {}

    def asker():
        out["granted"] = ask_short_slice(0.0005)
        out["slice"] = _slice_ns()

    th = threading.Thread(target=asker)
    before = _slice_ns()
    th.start()
    th.join()
    if out["granted"]:
        assert out["slice"] == 500_000
    assert _slice_ns() == before     # this thread is left as it was


def test_a_slice_out_of_range_is_refused_naming_it():
    with pytest.raises(ValueError, match="seconds"):
        ask_short_slice(0.5)
    assert 0.0001 <= SHORT_SLICE_S <= 0.1


def test_the_switch_interval_is_shortened_never_lengthened_and_the_old_one_given_back():
    saved = sys.getswitchinterval()
    try:
        sys.setswitchinterval(0.005)
        assert shorten_switch_interval() == 0.005
        assert sys.getswitchinterval() == pytest.approx(SWITCH_INTERVAL_S)
        sys.setswitchinterval(0.0002)
        assert shorten_switch_interval(0.002) == pytest.approx(0.0002)
        assert sys.getswitchinterval() == pytest.approx(0.0002)   # a shorter one in force is kept
        with pytest.raises(ValueError, match="seconds"):
            shorten_switch_interval(0.05)
    finally:
        sys.setswitchinterval(saved)


def test_real_time_for_the_calling_thread_only_its_children_normal_and_given_back():
    out = {}

    def asker():
        out["granted"] = ask_realtime(10)
        out["policy"] = os.sched_getscheduler(0)
        child = threading.Thread(target=lambda: out.setdefault("child", os.sched_getscheduler(0)))
        child.start()
        child.join()
        drop_realtime()
        out["after"] = os.sched_getscheduler(0)

    th = threading.Thread(target=asker)
    th.start()
    th.join()
    if out["granted"]:      # root or CAP_SYS_NICE (CI here); a normal user is refused, as below
        assert out["policy"] == os.SCHED_FIFO | os.SCHED_RESET_ON_FORK
    assert out["child"] == os.SCHED_OTHER and out["after"] == os.SCHED_OTHER
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


def test_real_time_refused_is_false_and_a_bad_priority_names_it(monkeypatch):
    def refuse(*args):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    assert ask_realtime() is False
    drop_realtime()       # nothing to give back, no error either
    with pytest.raises(ValueError, match="priority"):
        ask_realtime(0)
