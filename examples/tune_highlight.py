"""Tune only the shading of a given style (light direction, tone thresholds, highlight weight,
shininess and threshold, the skin's tone boundary) so that its highlight and tones land where a target drawing has them;
the geometry stays exactly as it is.

    python examples/tune_highlight.py

The target here is the ``long`` template rendered under another light; the script starts from
the template's own shading and prints how far the highlight moved towards the target's.
"""

import dataclasses

import numpy as np

from diffhair import build, head_camera, template
from diffhair.fit.optimise import refine_shading
from diffhair.fit.target import prepare_target
from diffhair.render import Renderer, Sharpness

SIZE = 256
style = template("long")
layout, hair, shading = build(style)
camera = head_camera(SIZE, SIZE, head_center=style.head_center, head_radius=style.head_radius)
renderer = Renderer(layout, SIZE, SIZE)

# The target: the same hair lit from higher up and to the left.
lit = dataclasses.replace(style.shading, light_direction=(-0.35, 0.75, 0.6))
_, _, target_shading = build(style.replace(shading=lit))
want = renderer(hair, target_shading, camera, Sharpness.hard())
a = np.asarray(want.composite)[..., 3:]
drawing = np.asarray(want.composite)[..., :3] * a + (1 - a) * np.array([0.85, 0.9, 0.95])
target = prepare_target(drawing, "color", size=SIZE)

tuned, info = refine_shading(layout, hair, shading, camera, {k: np.asarray(v) for k, v in target.maps.items()})
got = renderer(hair, tuned, camera, Sharpness.hard())
before = renderer(hair, shading, camera, Sharpness.hard())


def overlap(x, y):
    x, y = np.asarray(x) > 0.5, np.asarray(y) > 0.5
    return (x & y).sum() / max((x | y).sum(), 1)


print(f"shading cost {info['cost_before']:.4f} -> {info['cost_after']:.4f} (kept: {info['kept']}, "
      f"{info['steps']} LM steps)")
print(f"highlight IoU with the target: {overlap(before.highlight, want.highlight):.3f} -> "
      f"{overlap(got.highlight, want.highlight):.3f}")
print("light", np.round(np.asarray(tuned.light_direction), 3), "target", np.round(np.asarray(target_shading.light_direction), 3))
