"""BLAS thread control for the library's small-matrix numerics.

The periodic solvers, speed maps and Floquet scans work on many small matrices (tens to a few
thousand rows) batched over speeds. A multi-threaded BLAS gains nothing there and, on a shared
machine with fewer free cores than BLAS threads, loses a lot: threads spin and wait for each
other (measured 3-6x slower test suite, demo and maps on a loaded 2-core machine). Parallelism
belongs to batching over speeds and to processes, so these paths run with one BLAS thread.

Override with the environment variable ``GEARBOX_BLAS_THREADS``: a positive integer (that many
threads), or ``0`` / ``all`` to leave the BLAS as the process configured it (e.g. by
``OPENBLAS_NUM_THREADS``). The limit is applied through ``threadpoolctl`` when it is installed,
only for the duration of a library call, and restored afterwards; without ``threadpoolctl``
nothing is changed.

No numerics here and no import of third-party packages at import time.
"""
from __future__ import annotations

import functools
import os
import threading
from contextlib import contextmanager

ENVIRONMENT_VARIABLE = "GEARBOX_BLAS_THREADS"
DEFAULT_THREADS = 1

_state = threading.local()


def blas_thread_limit() -> int | None:
    """Number of BLAS threads the library's numerics use; None: no limit (left as configured).

    Read from ``GEARBOX_BLAS_THREADS`` at each call (default :data:`DEFAULT_THREADS`). A value
    that is not a non-negative integer or ``all`` is ignored (the default applies): a thread
    setting must never make a computation fail.
    """
    raw = os.environ.get(ENVIRONMENT_VARIABLE, "").strip().lower()
    if raw in ("0", "all", "none"):
        return None
    if raw.isdigit() and int(raw) > 0:
        return int(raw)
    return DEFAULT_THREADS


@contextmanager
def limited_blas_threads():
    """Context in which the BLAS uses :func:`blas_thread_limit` threads (re-entrant: nested
    uses cost nothing)."""
    depth = getattr(_state, "depth", 0)
    limit = blas_thread_limit()
    if depth or limit is None:
        _state.depth = depth + 1
        try:
            yield
        finally:
            _state.depth = depth
        return
    try:
        from threadpoolctl import threadpool_limits  # here: importing gearbox stays light
    except ImportError:                                # optional: then nothing is changed
        threadpool_limits = None
    _state.depth = 1
    try:
        if threadpool_limits is None:
            yield
        else:
            with threadpool_limits(limits=limit, user_api="blas"):
                yield
    finally:
        _state.depth = 0


def small_matrix_work(func):
    """Decorator: run ``func`` inside :func:`limited_blas_threads`."""
    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with limited_blas_threads():
            return func(*args, **kwargs)
    return wrapper
