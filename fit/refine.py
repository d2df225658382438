"""The shading after the trim, chosen by what the drawing's-size render shows.

The trim changes the strands, so the shading is fitted again to them
(:func:`~diffhair.fit.optimise.shading_candidates`: Adam's shading, the search's best, and
Levenberg-Marquardt from each). Those are ranked by :func:`~diffhair.fit.optimise.shading_cost`,
whose highlight part scores only where the merged strip points lie: a strip's extent is not in
it, so a low highlight threshold that links strips across strands past the drawn highlight can
cost less than the right one (the demo's band grew to twice the drawn one's area that way). The
final render is what the user gets, and it is made anyway, at the drawing's size: so each
candidate is rendered there, and the one whose tones and highlight match the drawing best is kept.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from diffhair.model import ShadingParams

from .optimise import ShadingCandidate


def highlight_miss(rendered: np.ndarray, drawn: np.ndarray) -> float:
    """One minus the Dice overlap of a rendered highlight layer (ink over 0.5) and the drawn
    highlight mask: 0 where both are empty, 1 where one is."""
    a, b = np.asarray(rendered) > 0.5, np.asarray(drawn, bool)
    total = int(a.sum()) + int(b.sum())
    return 0.0 if total == 0 else 1.0 - 2.0 * int(np.sum(a & b)) / total


def choose_shading(candidates: list[ShadingCandidate], render: Callable[[ShadingParams], object],
                   drawn_highlight: np.ndarray) -> tuple[ShadingParams, object, dict]:
    """The candidate with the least tone error (the hard particle errors of
    :func:`~diffhair.fit.optimise.tone_cost`) plus :func:`highlight_miss` of its ``render``
    (layers at the drawing's size), those layers, and what was compared (the report's
    ``refine``). The first candidate wins ties."""
    best, rows = None, []
    for c in candidates:
        layers = render(c.shading)
        cost = c.tone_cost + highlight_miss(layers.highlight, drawn_highlight)
        rows.append({"label": c.label, "cost": round(cost, 4), "tone_cost": round(c.tone_cost, 4),
                     "shading_cost": round(c.cost, 4), "steps": c.steps})
        if best is None or cost < best[0]:
            best = (cost, c, layers)
    cost, chosen, layers = best
    fitted = next((r["cost"] for r in rows if r["label"] == "fitted"), None)
    return chosen.shading, layers, {"cost_before": fitted, "cost_after": round(cost, 4), "kept": chosen.label,
                                    "steps": chosen.steps, "candidates": rows}
