"""The real-time renderer: the paper's GPU pipeline on OpenGL 3.3 core through moderngl.

    body pass      the head sphere ray-cast per pixel starts the reference      body.frag, head.glsl
                   buffer: the body's coverage and N.L where no hair is
    reference      runs of segment splats in the paper's order, the body's      reference.vert/.frag
                   depth test (the head cast again), N.L per pixel -> one
                   RGBA32UI texel a pixel (the topmost strand and its fade,
                   N.L, depth, coverages)                                       reference_buffer.glsl
    edges          what the Sobel reads of each pixel, as RGBA8 texels          edges.frag
    strips         linked highlight strips, the zigzag computed per pixel        strips.vert/.frag
    composite      body; the diffuse pass (the hair ramp per pixel, deferred)   composite.frag,
                   and the outline pass (Sobel over the edge texels) run        tones.glsl,
                   per pixel here; highlight; outlines                          outline.glsl

The outline and diffuse layers get targets of their own (outline.frag, diffuse.frag) only when a
frame is read back. Screen-space passes cover the frame's content rectangle (head and hair), not
the whole image, and the reference pass draws nearest-in-order first behind an "already drawn"
depth test, so pixels no one sees are not shaded.

Every program, buffer, texture and framebuffer is made once per renderer and reused; each frame
uploads the runs of splats in drawing order and the strip segments. The host side of a frame
(:mod:`diffhair.gl.frame`) runs the code the JAX renderer runs (the drawing order,
:func:`diffhair.order.draw_order`; the specular groups, links and strip geometry,
:mod:`diffhair.render.highlight`), so the two agree by construction where they can and are
compared in the tests where they cannot.
"""

from __future__ import annotations

import time
import warnings

import jax
import numpy as np

from ..camera import Camera
from ..errors import DiffhairError
from ..model import HairLayout, HairParams, Particles, ShadingParams, particles, root_fade, segment_ends
from ..order import draw_order
from ..constants import COVERAGE_CUT, ID_STEP, STRIP_DEPTH_TOLERANCE, max_groups
from ..render.pipeline import Layers
from .context import shader_source, shared_context
from .frame import (AA_PX, OUTLINE_SOFTNESS, RUN, _RUN_FLOATS, _frame_inputs, body_uniforms, content_rect,
                    head_footprint, splat_runs)
from .textures import RAMP_TEXELS, ramp_texture_data

#: The ring round the reference and edge targets (reference_buffer.glsl's PAD).
PAD = 1
#: Render targets per pixel: the RGBA32UI reference buffer and its RGBA8 edge texels, the diffuse
#: layer (RGBA float), the 8-bit picture and highlight, the outline layer (float) and the depth
#: buffer.
BYTES_PER_PIXEL = 16 + 4 + 16 + 4 + 1 + 4 + 4
MAX_BUFFER_BYTES = 3 * 2**30

_particles = jax.jit(particles)


class GLRenderer:
    """Renders one model's layout at one image size; ``ctx`` defaults to the process's shared
    headless EGL context (a window passes its own)."""

    def __init__(self, layout: HairLayout, width: int, height: int, ctx=None):
        import moderngl

        self.layout, self.width, self.height = layout, int(width), int(height)
        need = self.width * self.height * BYTES_PER_PIXEL
        if need > MAX_BUFFER_BYTES:
            raise DiffhairError(f"OpenGL: {self.width}x{self.height} needs {need / 2**30:.1f} GiB of render targets "
                                f"(at most {MAX_BUFFER_BYTES / 2**30:.0f}); render smaller, or with --backend jax")
        self.ctx = ctx if ctx is not None else shared_context()
        limit = int(self.ctx.info.get("GL_MAX_TEXTURE_SIZE", 16384))
        if max(self.width, self.height) + 2 * PAD > limit:
            raise DiffhairError(f"OpenGL: {self.width}x{self.height} is over this driver's {limit} px texture limit")
        self.max_groups = max_groups(layout.n_strands)
        self.enabled = {"body": True, "diffuse": True, "highlight": True, "outline": True}
        #: Skip the body test for particles the head cannot hide, and particles it hides wholly
        #: (False: test every fragment; the same picture, slower).
        self.cull = True
        #: Segment splats an instance of the reference pass draws at most (1: one instance a
        #: splat; the same picture, more fragments).
        self.run = RUN
        ctx = self.ctx
        size = (self.width, self.height)

        # The body's capsule count is compiled in: a style without one casts the head alone.
        body = {"BODY_CAPSULES": len(layout.body)}

        def program(vert: str, frag: str):
            return ctx.program(vertex_shader=shader_source(vert, body), fragment_shader=shader_source(frag, body))

        def target(components: int, dtype: str = "f4", size=size):
            tex = ctx.texture(size, components, dtype=dtype)
            tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
            tex.repeat_x = tex.repeat_y = False
            return tex

        self.programs = {name: program("rect.vert", f"{name}.frag")
                         for name in ("body", "edges", "outline", "diffuse", "composite")}
        self.programs["reference"] = ctx.program(vertex_shader=shader_source("reference.vert", {"RUN": RUN, **body}),
                                                 fragment_shader=shader_source("reference.frag", {"RUN": RUN, **body}))
        self.programs["strips"] = program("strips.vert", "strips.frag")

        # The reference and edge targets have a ring of PAD pixels round the image, drawn like the
        # rest, so the outline's Sobel reads its neighbours without a bounds test.
        padded = (self.width + 2 * PAD, self.height + 2 * PAD)
        t = self.textures = {"reference": target(4, "u4", size=padded),
                             "edges": target(4, "f1", size=padded),
                             "highlight": target(1, "f1"), "composite": target(4, "f1"), "ink": target(1),
                             "diffuse": target(4)}
        self.depth = ctx.depth_renderbuffer(padded)  # "already drawn" for the reference pass
        self.fbos = {
            "reference": ctx.framebuffer([t["reference"]], self.depth), "edges": ctx.framebuffer([t["edges"]]),
            "strips": ctx.framebuffer([t["highlight"]]), "composite": ctx.framebuffer([t["composite"]]),
            "outline": ctx.framebuffer([t["ink"]]), "diffuse": ctx.framebuffer([t["diffuse"]]),
        }
        self.ramp = ctx.texture((RAMP_TEXELS, 2), 4, dtype="f4")
        self.ramp.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self.ramp.repeat_x = self.ramp.repeat_y = False

        corners = np.array([[-1, -1], [1, -1], [-1, 1], [1, 1]], np.float32)
        unit = np.array([[0, 0], [1, 0], [0, 1], [1, 1]], np.float32)
        self.particle_buffer = ctx.buffer(reserve=max(layout.n_particles, 1) * _RUN_FLOATS * 4, dynamic=True)
        self.strip_buffer = ctx.buffer(reserve=self.max_groups * 12 * 4, dynamic=True)
        self.vaos = {name: ctx.vertex_array(self.programs[name], [])
                     for name in ("body", "edges", "outline", "diffuse", "composite")}
        self.vaos["reference"] = ctx.vertex_array(self.programs["reference"], [
            (ctx.buffer(corners.tobytes()), "2f", "corner"),
            (self.particle_buffer, "4f 4f 4f 4f 4f 4f 1f 4f 3f/i", "point0", "point1", "point2", "point3", "point4",
             "ndotl_a", "ndotl_b", "fades", "run"),
        ])
        self.vaos["strips"] = ctx.vertex_array(self.programs["strips"], [
            (ctx.buffer(unit.tobytes()), "2f", "corner"),
            (self.strip_buffer, "2f 2f 2f 1f 1f 1f 1f 1f 1f/i", "a", "b", "n", "hw", "zig", "rank", "links",
             "strength", "depth"),
        ])
        # Static per particle: the next particle along its strand (its segment splat's end), its
        # root fade (paper 3.3) and its strand.
        self._next = np.asarray(segment_ends(layout))
        self._fade = np.asarray(root_fade(np.asarray(layout.t)), np.float32)
        self._strand = np.asarray(layout.strand, np.float32)
        self._parts_key = self._host_key = self._tones = None
        self._shading = None  # the last frame's (its outline and diffuse layers are drawn on read)
        self._rect = (0, 0, self.width, self.height)
        self.last_stats: dict = {}

    # ------------------------------------------------------------------ frame

    def particles(self, hair: HairParams | Particles) -> Particles:
        """Particles of ``hair`` (control points through the spline, cached per object), or
        particles given directly (the physics' chain when animating)."""
        if isinstance(hair, Particles):
            return hair
        if self._parts_key is not hair:
            self._parts_key, self._parts = hair, _particles(self.layout, hair)
        return self._parts

    def render(self, hair: HairParams | Particles, shading: ShadingParams, camera: Camera,
               *, head_center=None, read: bool = True) -> Layers | None:
        """Draw one frame. With ``read`` the layers come back as numpy arrays (image rows top
        first); without, the frame stays on the GPU (benchmarks finish it with ``ctx.finish``)."""
        if (camera.width, camera.height) != (self.width, self.height):
            raise ValueError(f"camera is {camera.width}x{camera.height}, renderer {self.width}x{self.height}")
        start = time.perf_counter()
        parts = self.particles(hair)
        layout = self.layout
        center = np.asarray(layout.head_center if head_center is None else head_center, np.float32)
        # JAX computes the highlight strips on its own threads while the host does the rest.
        segments, dropped = _frame_inputs(layout, parts, shading, self.max_groups, camera)
        pos, widths, normals = self._host_arrays(parts)
        self._rect = content_rect(camera, pos, widths, center, float(layout.head_radius), body=layout.body)
        frame = self._frame_uniforms(camera, shading, center)
        host = time.perf_counter() - start
        self._draw_body(frame)

        start = time.perf_counter()
        # Nearest in drawing order first: the depth test keeps the first fragment at each pixel.
        order = draw_order(layout, pos, np.asarray(camera.eye))[::-1]
        runs = self._run_instances(order, pos, widths, normals @ np.asarray(shading.light_direction, np.float32))
        self.particle_buffer.write(runs.tobytes())
        host += time.perf_counter() - start
        self._draw_reference(frame, len(runs))

        start = time.perf_counter()
        segments = np.asarray(segments, np.float32)
        segments = segments[segments[:, 10] > 0]  # drawn segments have a strength
        if int(dropped):
            warnings.warn(f"diffhair GL renderer: {int(dropped)} highlight groups past capacity "
                          f"{self.max_groups}", RuntimeWarning, stacklevel=2)
        if len(segments):
            self.strip_buffer.write(segments.tobytes())
        self._set_shading(shading)
        host += time.perf_counter() - start
        self._draw_strips_and_composite(frame, shading, len(segments))
        self.last_stats = {"particles": len(order), "runs": len(runs), "strip_segments": len(segments),
                           "dropped_groups": int(dropped), "host_s": host, "content_rect": self._rect}
        self._shading = shading
        return self.read() if read else None

    def _run_instances(self, order: np.ndarray, pos: np.ndarray, widths: np.ndarray, ndotl: np.ndarray) -> np.ndarray:
        """The reference pass's instances, one row a run of splats (``order`` nearest first):
        reference.vert's inputs in their order."""
        splats, points, count, reverse = splat_runs(order, self._next[order], self.run)
        inst = np.empty((len(count), _RUN_FLOATS), np.float32)
        n_points = RUN + 1
        inst[:, :4 * n_points] = np.concatenate([pos[points], widths[points][..., None]], axis=-1).reshape(-1, 4 * n_points)
        inst[:, 4 * n_points:5 * n_points] = ndotl[points]
        inst[:, 5 * n_points:5 * n_points + RUN] = self._fade[splats]
        inst[:, -3], inst[:, -2], inst[:, -1] = self._strand[splats[:, 0]], count, reverse
        return inst

    def _host_arrays(self, parts: Particles) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, widths and normals of the particles on the host (kept while they are the same)."""
        if self._host_key is not parts:
            self._host_key = parts
            self._host = tuple(np.asarray(x, np.float32) for x in (parts.position, parts.width, parts.normal))
        return self._host

    def _set_shading(self, shading: ShadingParams) -> None:
        # The ramp changes with the tones only: a light that moves keeps the same (immutable) arrays.
        tones = (shading.hair_thresholds, shading.hair_colors, shading.skin_thresholds, shading.skin_colors)
        if self._tones is None or any(a is not b for a, b in zip(tones, self._tones)):
            self.ramp.write(ramp_texture_data(shading).tobytes())
            self._tones = tones if all(isinstance(a, jax.Array) for a in tones) else None

    def _rect_uniform(self, grow: int = 0) -> tuple:
        """The content rectangle grown by ``grow`` pixels, in the clip space of the image
        (``grow`` = 0) or of the padded targets (``grow`` = PAD: the ring the Sobel reads)."""
        x0, y0, x1, y1 = self._rect
        w, h = self.width + 2 * grow, self.height + 2 * grow
        x1, y1 = x1 + 2 * grow, y1 + 2 * grow  # shifted by grow, grown by grow
        return 2.0 * x0 / w - 1.0, 1.0 - 2.0 * y1 / h, 2.0 * x1 / w - 1.0, 1.0 - 2.0 * y0 / h

    def _outline_uniforms(self, shading: ShadingParams) -> dict:
        return {"threshold": float(shading.outline_threshold), "softness": OUTLINE_SOFTNESS}

    def _frame_uniforms(self, camera: Camera, shading: ShadingParams, center) -> dict:
        """The uniforms of one frame's passes, by what they describe."""
        rot = np.asarray(camera.rotation, np.float64)
        principal = np.asarray(camera.principal, np.float64)
        cam = {"cam_x": tuple(rot[0]), "cam_y": tuple(rot[1]), "cam_z": tuple(rot[2]),
               "eye": tuple(np.asarray(camera.eye, np.float64)), "focal": tuple(np.asarray(camera.focal, np.float64)),
               "principal": tuple(principal), "viewport": (self.width, self.height)}
        # The body, reference and edge passes draw into the padded targets: the image moved by PAD.
        padded = {**cam, "principal": tuple(principal + PAD), "viewport": (self.width + 2 * PAD, self.height + 2 * PAD)}
        u, v, reach = head_footprint(camera, center, float(self.layout.head_radius))
        body = body_uniforms(camera, self.layout.body)
        if body["body_count"]:  # the neck and shoulders reach past the head's footprint
            reach = 1e30
        head = {"head_center": tuple(center), "head_radius": float(self.layout.head_radius),
                "head_px": (u + PAD, v + PAD, reach), "body_shown": self.enabled["body"], **body}
        return {"cam": cam, "padded": padded, "head": head, "light": tuple(np.asarray(shading.light_direction, np.float64))}

    def _draw_body(self, frame: dict) -> None:
        import moderngl

        ctx = self.ctx
        ctx.disable(moderngl.CULL_FACE | moderngl.BLEND)
        # Only these two are read outside the content rectangle (the strips' quads reach past
        # it; the composite is the picture): the body and edge passes write the others wherever they are read.
        self.fbos["strips"].clear()
        self.fbos["composite"].clear()
        # The body pass also starts the reference buffer and the depth test inside the rectangle.
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.depth_func = "1"  # always: write the rectangle's depth of 1
        self._bind(self.programs["body"], frame["padded"], rect=self._rect_uniform(PAD), **frame["head"],
                   light_direction=frame["light"], aa_px=AA_PX)
        self.fbos["reference"].use()
        self.vaos["body"].render(moderngl.TRIANGLE_STRIP, vertices=4)
        ctx.disable(moderngl.DEPTH_TEST)

    def _draw_reference(self, frame: dict, n_runs: int) -> None:
        import moderngl

        ctx = self.ctx
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.depth_func = "<"  # billboards at depth 0.5: the first drawn at a pixel stays
        self._bind(self.programs["reference"], frame["padded"], **frame["head"], cull=self.cull, aa_px=AA_PX)
        self.fbos["reference"].use()
        self.vaos["reference"].render(moderngl.TRIANGLE_STRIP, vertices=4, instances=n_runs)
        ctx.disable(moderngl.DEPTH_TEST)
        self._bind(self.programs["edges"], frame["padded"], rect=self._rect_uniform(PAD),
                   textures={"reference": self.textures["reference"]})
        self.fbos["edges"].use()
        self.vaos["edges"].render(moderngl.TRIANGLE_STRIP, vertices=4)

    def _draw_strips_and_composite(self, frame: dict, shading: ShadingParams, n_segments: int) -> None:
        import moderngl

        ctx, p, t = self.ctx, self.programs, self.textures
        if n_segments and self.enabled["highlight"]:
            self._bind(p["strips"], frame["cam"], aa_px=AA_PX,
                       ztol=STRIP_DEPTH_TOLERANCE * float(self.layout.head_radius), textures={"reference": t["reference"]})
            self.fbos["strips"].use()
            ctx.enable(moderngl.BLEND)
            ctx.blend_func = moderngl.ONE, moderngl.ONE_MINUS_SRC_COLOR  # 1 - (1 - a)(1 - b)
            self.vaos["strips"].render(moderngl.TRIANGLE_STRIP, vertices=4, instances=n_segments)
            ctx.disable(moderngl.BLEND)

        spec = np.asarray(shading.spec_color, np.float64) * np.asarray(shading.light_color, np.float64)
        passes = (self.enabled["diffuse"], self.enabled["highlight"], self.enabled["outline"])
        self._bind(p["composite"], {}, rect=self._rect_uniform(), **self._outline_uniforms(shading),
                   spec_color=tuple(spec), outline_color=tuple(np.asarray(shading.outline_color, np.float64)),
                   passes=passes, textures={"reference": t["reference"], "edges": t["edges"], "ramp": self.ramp,
                                            "highlight": t["highlight"]})
        self.fbos["composite"].use()
        self.vaos["composite"].render(moderngl.TRIANGLE_STRIP, vertices=4)

    @staticmethod
    def _bind(program, uniforms: dict, textures: dict | None = None, **more) -> None:
        for name, value in {**uniforms, **more}.items():
            if name in program:  # the compiler drops uniforms a pass does not use
                program[name].value = value
        for unit, (name, tex) in enumerate((textures or {}).items()):
            tex.use(location=unit)
            if name in program:
                program[name].value = unit

    # ------------------------------------------------------------------ read-back

    def _layer_passes(self, shading: ShadingParams) -> None:
        """The outline and diffuse layers into targets of their own (the composite computed
        them per pixel without storing them)."""
        import moderngl

        rect, t = {"rect": self._rect_uniform()}, self.textures
        for name in ("outline", "diffuse"):
            self.fbos[name].clear()
            if name == "outline" and not self.enabled["outline"]:
                continue
            self._bind(self.programs[name], {}, **rect, **self._outline_uniforms(shading),
                       textures={"reference": t["reference"], "edges": t["edges"], "ramp": self.ramp})
            self.fbos[name].use()
            self.vaos[name].render(moderngl.TRIANGLE_STRIP, vertices=4)

    def _read(self, name: str, components: int, dtype=np.float32) -> np.ndarray:
        tex = self.textures[name]
        if tex.dtype == "f1":  # 8-bit targets (the picture, the highlight) read as floats in [0, 1]
            data = np.frombuffer(tex.read(), np.uint8).astype(np.float32) / 255.0
        else:
            data = np.frombuffer(tex.read(), dtype)
        return data.reshape(tex.height, tex.width, components)[::-1].copy()  # GL rows start at the bottom

    def read(self) -> Layers:
        """The last frame's layers, as the JAX renderer names them; nothing outside the frame's
        content rectangle (the targets are not cleared there)."""
        if self._shading is None:
            raise ValueError("GLRenderer.read: no frame rendered yet")
        self._layer_passes(self._shading)
        x0, y0, x1, y1 = self._rect
        inside = np.zeros((self.height, self.width), bool)
        inside[y0:y1, x0:x1] = True
        ref = self._read("reference", 4, np.uint32)[PAD:-PAD, PAD:-PAD] * inside[..., None]
        strand = (ref[..., 0] & 0xFFFF).astype(np.int64) - 1
        fade = (ref[..., 0] >> 16).astype(np.float32) / 65535.0
        depth = ref[..., 2].view(np.float32)
        coverage = (ref[..., 3] & 0xFFFF).astype(np.float32) / 65535.0
        body = (ref[..., 3] >> 16).astype(np.float32) / 65535.0
        # The JAX renderer's reference layer: the topmost strand's identity vector, faded.
        ids = np.asarray(self.layout.ids, np.float32)[np.maximum(strand, 0)] / np.float32(ID_STEP)
        ids *= (fade * coverage * (strand >= 0))[..., None]
        comp = self._read("composite", 4)
        hair = np.concatenate([comp[..., :3], coverage[..., None]], axis=-1)
        return Layers(composite=comp, hair=hair, coverage=coverage, outline=self._read("ink", 1)[..., 0],
                      highlight=self._read("highlight", 1)[..., 0] * coverage,
                      diffuse=self._read("diffuse", 4)[..., :3], depth=np.where(coverage > COVERAGE_CUT, depth, 0.0),
                      reference=np.concatenate([ids, coverage[..., None], body[..., None]], axis=-1),
                      strand=strand.astype(np.int32), stats=dict(self.last_stats))

    def release(self) -> None:
        for group in (self.vaos, self.fbos, self.textures, self.programs):
            for obj in group.values():
                obj.release()
        for obj in (self.ramp, self.particle_buffer, self.strip_buffer, self.depth):
            obj.release()
