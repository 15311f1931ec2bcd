"""The simulated camera's benchmarks (``python -m hilrig.bench simdrone`` and ``mission``): what they
count and how they refuse bad arguments; the flights themselves are the benchmarks' own (minutes)."""

from __future__ import annotations

import os
import subprocess
import sys
import time

from hilrig.bench import mission, simdrone


def test_timing_errors_count_the_triggers_that_got_no_frame():
    checks = {"triggers": [1, 2, 3, 1, 2, 3], "frames": [{"error_ms": -12.0}, {"error_ms": 4.5}, {"error_ms": None},
                                                        {"error_ms": 30.0}]}
    assert mission.timing_errors(checks) == ([-12.0, 4.5, 30.0], 3)
    assert mission.timing_errors({}) == ([], 0)


def test_process_cpu_sees_this_process_and_a_busy_child():
    child = subprocess.Popen([sys.executable, "-c", "import time\nt = time.process_time()\n"
                              "while time.process_time() - t < 0.3: pass\ntime.sleep(30)"])
    try:
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            seen = simdrone._process_cpu()
            if child.pid in seen and seen[child.pid][1] >= 0.25:
                break
            time.sleep(0.1)
        assert child.pid in seen and seen[child.pid][1] >= 0.25
        assert seen[child.pid][0].startswith("python")
        assert os.getpid() in seen
    finally:
        child.kill()
        child.wait()


def test_bad_arguments_are_one_line_and_a_non_zero_exit(capsys):
    assert mission.main(["--scenarios", "no-such-scene"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("mission bench: scenario: 'no-such-scene'") and err.count("\n") == 1
    assert mission.main(["--scenarios", ","]) == 2
    assert capsys.readouterr().err == "mission bench: --scenarios: no scenario given\n"
    assert simdrone.main(["--frames", "1"]) == 2
    assert capsys.readouterr().err.count("\n") == 1
    assert simdrone.main(["--scenario", "no-such-scene", "--no-flight"]) == 2
    assert "no-such-scene" in capsys.readouterr().err
