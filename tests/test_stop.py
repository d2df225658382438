"""diffhair.stop: a stop that Python swallows (raised inside a garbage-collection callback) is
neither reported as a traceback nor lost: the next check raises it."""

import gc
import os
import signal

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
