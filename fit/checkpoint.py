"""A fit's files while it runs: the output folder checked, the checkpoint written (Adam's
parameters and state, the history, the renderer's capacities) with the style beside it, and read
back for ``--resume`` only where it belongs to this very fit under this very code."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from diffhair.errors import DiffhairError
from diffhair.io import atomic_write_bytes
from diffhair.model import to_style
from diffhair.render.pipeline import RenderConfig
from diffhair.style import save_style

from . import report
from .candidate import Candidate
from .options import FitOptions

CHECKPOINT = "checkpoint.npz"


def check_out(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise DiffhairError(f"--out {out}: cannot create the folder ({e.strerror or e})") from None
    if not out.is_dir():
        raise DiffhairError(f"--out {out}: not a folder")
    probe = out / ".diffhair-write-test"
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise DiffhairError(f"--out {out}: folder is not writable ({e.strerror or e})") from None


def save_progress(out: Path, cand: Candidate, history: list, step: int, fingerprint: dict, phase: str,
                   config: RenderConfig, planned: int) -> None:
    """The checkpoint, then the style it holds: wherever a checkpoint is, a style.json of at
    least that progress is beside it (both written atomically), and no earlier fit's outputs."""
    report.clear_outputs(out)
    save_checkpoint(out, cand, history, step, fingerprint, phase, config, planned)
    hair, shading = cand.stage.hair()
    save_style(to_style(cand.style, cand.layout, hair, shading), out / "style.json")


def save_checkpoint(out: Path, cand: Candidate, history: list, step: int, fingerprint: dict,
                     phase: str = "main", config: RenderConfig | None = None, planned: int | None = None) -> None:
    import io

    p_leaves = jax.tree.leaves(cand.stage.p)
    s_leaves = jax.tree.leaves(cand.stage.state)
    arrays = {f"p{i}": np.asarray(x) for i, x in enumerate(p_leaves)}
    arrays |= {f"s{i}": np.asarray(x) for i, x in enumerate(s_leaves)}
    # The initial shape as growth left it (the offsets are from it), and what grew.
    arrays |= {"h0_points": np.asarray(cand.hair0.points), "h0_widths": np.asarray(cand.hair0.widths)}
    meta = {"fingerprint": fingerprint, "template": cand.name, "step": step, "history": history,
            "planned": planned if planned is not None else step,
            "phase": phase, "n_p": len(p_leaves), "n_s": len(s_leaves), "grown": cand.grown,
            # the renderer's capacities as they stood: a resumed fit runs the very same programs
            "config": asdict(config) if config is not None else None}
    buf = io.BytesIO()
    np.savez(buf, meta=np.frombuffer(json.dumps(meta).encode(), np.uint8), **arrays)
    atomic_write_bytes(out / CHECKPOINT, buf.getvalue())


def resumable(path: Path, options: FitOptions, fingerprint: dict) -> bool:
    """Whether ``fit(..., resume=True)`` would continue the checkpoint at ``path`` (one of this
    very fit, under this code, that these options' steps continue)."""
    try:
        return load_checkpoint(path, fingerprint, options.steps) is not None
    except DiffhairError:
        return False


def load_checkpoint(path: Path, fingerprint: dict, steps: int) -> dict | None:
    import zipfile

    if not path.exists():
        raise DiffhairError(f"--resume: no checkpoint at {path}")
    try:
        with open(path, "rb") as f, np.load(f, allow_pickle=False) as z:  # closed even when not a zip
            meta = json.loads(bytes(z["meta"]).decode())
            _check_code(path, meta, fingerprint)  # first: another version's metadata may differ
            _check_checkpoint_meta(meta)
            meta["p"] = [z[f"p{i}"] for i in range(meta["n_p"])]
            meta["s"] = [z[f"s{i}"] for i in range(meta["n_s"])]
            meta["h0"] = (z["h0_points"], z["h0_widths"]) if {"h0_points", "h0_widths"} <= set(z.files) else None
    except (OSError, ValueError, KeyError, TypeError, UnicodeDecodeError, zipfile.BadZipFile, EOFError) as e:
        raise DiffhairError(f"--resume: {path} is not a diffhair checkpoint ({e})") from None
    if meta["fingerprint"] != fingerprint:
        diff = sorted(k for k in fingerprint if meta["fingerprint"].get(k) != fingerprint[k])
        raise DiffhairError(f"--resume: {path} belongs to another fit (differs in {', '.join(diff)})")
    least = max(meta["planned"], meta["step"])
    if steps < least:
        raise DiffhairError(f"--resume: {path} is a fit of {meta['planned']} steps that has done {meta['step']}; "
                            f"--steps {steps} would not continue it (give --steps {least} or more)")
    return meta


def _check_code(path: Path, meta, fingerprint: dict) -> None:
    """Refuse a checkpoint of other code (the resumed fit would not be the uninterrupted one)."""
    theirs = meta.get("fingerprint") if isinstance(meta, dict) else None
    theirs = theirs.get("code") if isinstance(theirs, dict) else None
    if theirs != fingerprint["code"]:
        raise DiffhairError(f"--resume: {path} was written by another version of diffhair "
                            f"({theirs or 'an older one'}, this is {fingerprint['code']}); fit again without --resume")


def _check_checkpoint_meta(meta) -> None:
    """A checkpoint's metadata as ``save_checkpoint`` writes it, or ValueError/TypeError."""
    if not isinstance(meta, dict):
        raise TypeError(f"metadata is a JSON {type(meta).__name__}, not an object")
    kinds = {"fingerprint": dict, "template": str, "step": int, "history": list, "phase": str, "planned": int,
             "n_p": int, "n_s": int}
    for key, kind in kinds.items():
        if not isinstance(meta.get(key), kind) or isinstance(meta.get(key), bool):
            raise TypeError(f"metadata {key!r} is missing or not a {kind.__name__}")
    if meta["phase"] not in ("trials", "main"):
        raise ValueError(f"metadata phase {meta['phase']!r}")
    if not 0 <= meta["step"] <= 100_000 or len(meta["history"]) != meta["step"]:
        raise ValueError(f"step {meta['step']} with {len(meta['history'])} steps of history")
    if not 1 <= meta["planned"] <= 100_000:
        raise ValueError(f"a fit planned for {meta['planned']} steps")
    if not all(isinstance(h, dict) and all(isinstance(v, (int, float)) for v in h.values()) for h in meta["history"]):
        raise TypeError("history entries are not objects of numbers")
    if not (0 < meta["n_p"] < 1000 and 0 < meta["n_s"] < 1000):
        raise ValueError(f"{meta['n_p']} parameter and {meta['n_s']} state arrays")
    grown = meta.get("grown", [])
    if not isinstance(grown, list) or not all(isinstance(e, dict) and type(e.get("step")) is int for e in grown):
        raise TypeError("metadata 'grown' is not a list of growth events")
    config = meta.get("config")
    if config is not None:
        fields = set(RenderConfig.__dataclass_fields__)
        if not isinstance(config, dict) or set(config) != fields or not all(
                type(v) is int and 0 < v <= 1 << 26 for v in config.values()):
            raise ValueError("renderer capacities are not RenderConfig's positive integers")


def restore(ckpt: dict, p, state):
    def fill(tree, leaves):
        treedef = jax.tree.structure(tree)
        old = jax.tree.leaves(tree)
        if len(old) != len(leaves) or any(np.shape(a) != np.shape(b) for a, b in zip(old, leaves)):
            raise DiffhairError("--resume: the checkpoint does not match this version's model")
        return jax.tree.unflatten(treedef, [jnp.asarray(b, dtype=jnp.asarray(a).dtype) for a, b in zip(old, leaves)])

    return fill(p, ckpt["p"]), fill(state, ckpt["s"])


def restore_initial(c: Candidate, ckpt: dict) -> None:
    """The candidate's initial shape as the checkpointed fit had grown it."""
    if ckpt["h0"] is None or ckpt["h0"][0].shape != c.hair0.points.shape or ckpt["h0"][1].shape != c.hair0.widths.shape:
        raise DiffhairError("--resume: the checkpoint does not hold this model's initial shape (h0_points, h0_widths)")
    points, widths = ckpt["h0"]
    c.hair0 = type(c.hair0)(jnp.asarray(points, c.hair0.points.dtype), jnp.asarray(widths, c.hair0.widths.dtype))
    c.problem = c.problem._replace(hair0=c.hair0)
    c.grown = list(ckpt.get("grown", []))
