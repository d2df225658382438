"""Stopping on Ctrl-C or SIGTERM.

The handler raises KeyboardInterrupt wherever Python is, so a long compile or a slow write stops
at once, except inside an import (a native module stopped half-initialised breaks the process),
where it waits for the next :func:`check` as it does inside :func:`deferred`. Where Python swallows it (raised inside a garbage-collection callback or a finaliser, it
is only reported as "Exception ignored"), the request stays set, the report is not printed, and
long-running work (the fit's steps) raises it again at its next :func:`check`.

Once a stop is under way, further signals are ignored: a second Ctrl-C must not break the
checkpoint and style writes the first one asked for (nor escape as a bare KeyboardInterrupt).
For the process's own command line (``final``), they stay ignored after the work stops, so a
second SIGTERM while the process exits does not turn its exit code 130 into 143.
"""

from __future__ import annotations

import signal
import sys
from contextlib import contextmanager

_requested = False
_deferring = 0


def _handler(signum, frame):
    global _requested
    if _requested:  # the stop asked for is under way
        return
    _requested = True
    # Inside deferred(), or inside an import: noted, raised at the next check(). A native
    # module (jaxlib's, above all) interrupted while it initialises leaves the process broken:
    # an ImportError, SIGSEGV or abort a moment later (seen for stops 0.1-0.3 s after start).
    if not _deferring and not _importing(frame):
        raise KeyboardInterrupt


def _importing(frame) -> bool:
    while frame is not None:
        if frame.f_code.co_filename.startswith("<frozen importlib"):
            return True
        frame = frame.f_back
    return False


def check() -> None:
    """Raise KeyboardInterrupt if a stop was asked for and not yet raised where it counts."""
    if _requested:
        raise KeyboardInterrupt


@contextmanager
def deferred():
    """Work that must finish once started (a fit's set of outputs): a stop asked for inside it
    is kept for the next :func:`check` instead of raised."""
    global _deferring
    _deferring += 1
    try:
        yield
    finally:
        _deferring -= 1


@contextmanager
def stop_on_signals(final: bool = False):
    """SIGINT and SIGTERM stop the work inside (as KeyboardInterrupt); restored on the way out,
    or, with ``final`` and a stop asked for, ignored from then on (the process is exiting)."""
    global _requested
    _requested = False
    previous = {s: signal.signal(s, _handler) for s in (signal.SIGINT, signal.SIGTERM)}
    previous_hook = sys.unraisablehook

    def hook(unraisable):
        if not issubclass(unraisable.exc_type, KeyboardInterrupt):  # ours: kept, raised at check()
            previous_hook(unraisable)

    sys.unraisablehook = hook
    try:
        yield
    finally:
        sys.unraisablehook = previous_hook
        for s, h in previous.items():
            signal.signal(s, signal.SIG_IGN if final and _requested else h)
        _requested = False


def requested() -> bool:
    """Whether a stop was asked for (and the work should end at its next chance)."""
    return _requested


def request() -> None:
    """Ask for a stop from within the process (another thread, a callback): the work raises
    KeyboardInterrupt at its next :func:`check`, as it would after Ctrl-C."""
    global _requested
    _requested = True
