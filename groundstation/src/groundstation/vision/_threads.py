"""One-thread sections for the small numerical work after frame 3.

The matrices of a decision are small (a few hundred points): OpenBLAS and OpenMP threads cost more
to wake, and fight OpenCV's own pool for the two cores, than the work itself (a 230 x 450
descriptor product took 9 ms threaded, 0.3 ms on one thread). threadpoolctl limits them only
inside the ``with`` block, so the caller's process keeps its settings.

The limit is process-wide, and a symmetric analyser runs the mirror image's analysis in another
thread: the sections are counted, the first to enter sets the limit and the last to leave restores
the original, whatever order the threads enter and leave in.
"""

from __future__ import annotations

import contextlib
import functools
import threading

from threadpoolctl import ThreadpoolController


@functools.lru_cache(maxsize=None)
def _controller() -> ThreadpoolController:
    import sklearn.cluster  # noqa: F401  (loads the OpenMP runtime, so the controller sees it)

    return ThreadpoolController()


_LOCK = threading.Lock()
_ACTIVE = {"depth": 0, "limiter": None}


@contextlib.contextmanager
def single_threaded():
    """A context manager limiting BLAS and OpenMP pools to one thread (thread-safe, nestable)."""
    with _LOCK:
        if _ACTIVE["depth"] == 0:
            _ACTIVE["limiter"] = _controller().limit(limits=1)
        _ACTIVE["depth"] += 1
    try:
        yield
    finally:
        with _LOCK:
            _ACTIVE["depth"] -= 1
            if _ACTIVE["depth"] == 0:
                _ACTIVE["limiter"].restore_original_limits()
                _ACTIVE["limiter"] = None
