"""A fit's folder holds one fit's complete outputs or a marked checkpoint, never a mix (issue 16):
a stop while the outputs are written waits until the set is complete, and a fit that starts
writing into a folder first removes an earlier fit's set, its report first."""

import os
import signal
import threading
from types import SimpleNamespace

import numpy as np
import pytest

from diffhair import stop, template
from diffhair.fit import report
from diffhair.fit import FitInterrupted, FitOptions, fit

DRAWING = os.path.join(os.path.dirname(__file__), "..", "docs", "drawings", "bob.png")


def _fake_fit(h=24, w=32):
    rng = np.random.default_rng(0)
    hair = np.zeros((h, w), bool)
    hair[4:20, 6:26] = True
    target = SimpleNamespace(hair=hair, rgb=rng.random((h, w, 3)), palette={"background": [(1.0, 1.0, 1.0)]})
    comp = np.concatenate([rng.random((h, w, 3)), hair[..., None].astype(float)], axis=-1)
    layers = SimpleNamespace(composite=comp, coverage=hair.astype(float), hair=comp, outline=np.zeros((h, w)),
                             highlight=np.zeros((h, w)))
    rep = {"loss_history": {"total": [1.0, 0.5, 0.25]}, "hair_iou": 0.9}
    return target, layers, rep


def test_a_stop_while_the_outputs_are_written_waits_for_the_whole_set(tmp_path, monkeypatch):
    real = report.save_png
    calls = []

    def ctrl_c_at_the_first_picture(path, image):
        if not calls:
            os.kill(os.getpid(), signal.SIGINT)
            signal.pthread_kill(threading.main_thread().ident, 0)  # the handler runs here
        calls.append(path)
        real(path, image)

    monkeypatch.setattr(report, "save_png", ctrl_c_at_the_first_picture)
    target, layers, rep = _fake_fit()
    with stop.stop_on_signals():
        report.write_outputs(tmp_path, target, template("bob"), layers, rep)
        for name in report.FINAL_OUTPUTS + ("style.json",):
            assert (tmp_path / name).exists(), name
        with pytest.raises(KeyboardInterrupt):  # the stop is kept for the next check
            stop.check()


def test_an_interrupted_fit_leaves_no_earlier_fits_outputs_beside_its_checkpoint(tmp_path, monkeypatch):
    target, layers, rep = _fake_fit()
    report.write_outputs(tmp_path, target, template("bob"), layers, rep)  # an earlier fit's set

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("diffhair.fit.run._trials", interrupted)
    with pytest.raises(FitInterrupted):
        fit(DRAWING, tmp_path, FitOptions(steps=4, size=64, head_box=(151, 145, 361, 355)), progress=False,
            log=lambda *a: None)
    left = sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith("."))
    assert left == ["checkpoint.npz", "style.json"], left
