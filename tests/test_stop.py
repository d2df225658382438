"""diffhair.stop: a stop that Python swallows (raised inside a garbage-collection callback) is
neither reported as a traceback nor lost: the next check raises it."""

import gc
import os
import signal
import threading

import pytest

from diffhair import stop


def test_a_stop_swallowed_in_a_gc_callback_is_raised_at_the_next_check(capsys):
    def collecting(phase, info):
        if phase == "start":
            os.kill(os.getpid(), signal.SIGTERM)  # the handler raises inside this callback

    with stop.stop_on_signals():
        gc.callbacks.append(collecting)
        try:
            gc.collect()  # Python reports and swallows the KeyboardInterrupt raised in the callback
        finally:
            gc.callbacks.remove(collecting)
        assert "Traceback" not in capsys.readouterr().err
        with pytest.raises(KeyboardInterrupt):
            stop.check()
    stop.check()  # outside, nothing is pending
    assert signal.getsignal(signal.SIGTERM) is not stop._handler


def test_a_second_signal_during_the_stop_changes_nothing():
    # What the caller had (Python's default_int_handler, or SIG_IGN in an xdist worker started
    # after another crashed) must come back.
    before = signal.getsignal(signal.SIGINT)
    with stop.stop_on_signals():
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            signal.pthread_kill(threading.main_thread().ident, 0)  # let the handler run
        # The checkpoint and style writes happen here: a second Ctrl-C or SIGTERM must not
        # break them, nor escape as a bare KeyboardInterrupt.
        os.kill(os.getpid(), signal.SIGTERM)
        os.kill(os.getpid(), signal.SIGINT)
        with pytest.raises(KeyboardInterrupt):  # the stop is still asked for
            stop.check()
    assert signal.getsignal(signal.SIGINT) is before  # a library's caller's again


def test_the_command_line_ignores_signals_after_it_was_stopped():
    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with stop.stop_on_signals(final=True):
            with pytest.raises(KeyboardInterrupt):
                os.kill(os.getpid(), signal.SIGTERM)
                signal.pthread_kill(threading.main_thread().ident, 0)
        # Exiting with 130 now: a second SIGTERM must not kill the process as 143.
        assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        for s, h in previous.items():
            signal.signal(s, h)
        with stop.stop_on_signals(final=True):
            pass  # not stopped: the handlers before it come back
        assert signal.getsignal(signal.SIGINT) is previous[signal.SIGINT]
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def test_a_stop_inside_deferred_work_waits_for_the_next_check():
    with stop.stop_on_signals():
        with stop.deferred():
            os.kill(os.getpid(), signal.SIGTERM)
            signal.pthread_kill(threading.main_thread().ident, 0)  # the handler runs: no raise
            done = True
        assert done
        with pytest.raises(KeyboardInterrupt):
            stop.check()


def test_a_stop_inside_an_import_waits_for_the_import_to_finish(tmp_path, monkeypatch):
    """A native module interrupted while it initialises breaks the process (jaxlib's: an
    ImportError, SIGSEGV or abort); so inside an import a stop is noted, the import completes,
    and the stop is raised at the next check."""
    import importlib
    import sys

    (tmp_path / "slow_module.py").write_text(
        "import os, signal\nos.kill(os.getpid(), signal.SIGINT)\nfor _ in range(10000):\n    pass\nDONE = True\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with stop.stop_on_signals():
        module = importlib.import_module("slow_module")  # no KeyboardInterrupt here
        assert module.DONE
        with pytest.raises(KeyboardInterrupt):
            stop.check()
    sys.modules.pop("slow_module", None)


def test_the_command_line_module_loads_without_jax():
    """``diffhair --help`` and bad arguments answer at once, and the stop handler is in place
    before the heavy imports start (diffhair/__init__.py loads its names on first use)."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-c", "import sys, diffhair.cli; print(sorted(m for m in ('jax', 'numpy', "
                        "'moderngl') if m in sys.modules)); import diffhair; print(diffhair.template.__module__)"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["[]", "diffhair.templates"]
