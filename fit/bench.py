"""The demo figures of ``diffhair bench`` (SPEC 7)."""

from __future__ import annotations

import time


def run_demo_bench() -> dict:
    """``diffhair demo`` in this process with default settings and no compile cache on disk:
    its wall time, and the part of it spent tracing, lowering and compiling (summed from JAX's
    own compile events)."""
    import tempfile

    import jax

    from diffhair.cli import DEMO_HEAD_BOX

    from .options import FitOptions
    from .run import fit

    compile_s = [0.0]
    events = ("/jax/core/compile/jaxpr_trace_duration", "/jax/core/compile/jaxpr_to_mlir_module_duration",
              "/jax/core/compile/backend_compile_duration")

    def listen(event, duration, **_):
        if event in events:
            compile_s[0] += duration

    jax.monitoring.register_event_duration_secs_listener(listen)
    from importlib.resources import files

    with tempfile.TemporaryDirectory() as out:
        t = time.perf_counter()
        result = fit(str(files("diffhair") / "data" / "demo.png"), out, FitOptions(head_box=DEMO_HEAD_BOX),
                     progress=False, log=lambda *_: None)
        demo_s = time.perf_counter() - t
    jax.monitoring.unregister_event_duration_listener(listen)
    return {"demo_s": round(demo_s, 1), "demo_compile_s": round(compile_s[0], 1),
            "demo_hair_iou": round(result.report["hair_iou"], 3), "demo_template": result.report["template"],
            "demo_steps": result.report["steps"]}
