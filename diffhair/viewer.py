"""``diffhair view``: the GL renderer in an interactive window (glfw).

Left drag orbits the camera, right drag moves the light, the wheel zooms; keys 1-4 toggle the
body, diffuse, highlight and outline passes, P starts and stops the physics (sway), R resets,
Esc quits. Needs a display and the ``view`` extra (``pip install 'diffhair[view]'``).
"""

from __future__ import annotations

import os

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .camera import head_camera
from .errors import DiffhairError
from .style import Style

HELP = "drag: orbit | right drag: light | wheel: zoom | 1-4: body, diffuse, highlight, outline | P: physics | R: reset | Esc"


def _open_window(width: int, height: int, title: str):
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise DiffhairError("view: no display here (DISPLAY and WAYLAND_DISPLAY are unset); "
                            "use 'diffhair render' or 'diffhair animate', which run headless")
    try:
        import glfw
    except ImportError:
        raise DiffhairError("view: the window needs glfw (pip install 'diffhair[view]')") from None
    if not glfw.init():
        raise DiffhairError("view: cannot open a window on this display (glfw.init failed)")
    glfw.window_hint(glfw.CONTEXT_VERSION_MAJOR, 3)
    glfw.window_hint(glfw.CONTEXT_VERSION_MINOR, 3)
    glfw.window_hint(glfw.OPENGL_PROFILE, glfw.OPENGL_CORE_PROFILE)
    glfw.window_hint(glfw.OPENGL_FORWARD_COMPAT, True)
    glfw.window_hint(glfw.RESIZABLE, False)
    window = glfw.create_window(width, height, title, None, None)
    if not window:
        glfw.terminate()
        raise DiffhairError("view: the display gave no OpenGL 3.3 core context")
    glfw.make_context_current(window)
    glfw.swap_interval(1)
    return glfw, window


def view(style: Style, size: tuple[int, int], frames: int | None = None, screenshot=None) -> int:
    """Run the window until it is closed, or for ``frames`` frames; ``screenshot`` saves the
    last frame shown (PNG)."""
    import moderngl

    from .animate import FPS, simulate
    from .gl import GLRenderer
    from .gl.context import shader_source
    from .model import build

    w, h = size
    glfw, window = _open_window(w, h, f"diffhair: {style.name}  ({HELP})")
    try:
        ctx = moderngl.create_context()
        layout, hair, shading = build(style)
        fw, fh = glfw.get_framebuffer_size(window)
        renderer = GLRenderer(layout, fw, fh, ctx=ctx)
        present = ctx.program(vertex_shader=shader_source("fullscreen.vert"), fragment_shader=shader_source("present.frag"))
        present["background"].value = (1.0, 1.0, 1.0)
        quad = ctx.vertex_array(present, [])
        state = {"yaw": 0.0, "pitch": 0.0, "zoom": 1.0, "light": np.asarray(shading.light_direction, np.float64),
                 "drag": None, "last": None, "physics": None}
        keys = {glfw.KEY_1: "body", glfw.KEY_2: "diffuse", glfw.KEY_3: "highlight", glfw.KEY_4: "outline"}

        def on_key(win, key, scancode, action, mods):
            if action != glfw.PRESS:
                return
            if key == glfw.KEY_ESCAPE:
                glfw.set_window_should_close(win, True)
            elif key in keys:
                renderer.enabled[keys[key]] = not renderer.enabled[keys[key]]
            elif key == glfw.KEY_P:
                state["physics"] = None if state["physics"] else simulate(style, "sway", 2 * FPS, warmup=False)
            elif key == glfw.KEY_R:
                state.update(yaw=0.0, pitch=0.0, zoom=1.0, light=np.asarray(shading.light_direction, np.float64),
                             physics=None)

        def on_button(win, button, action, mods):
            state["drag"] = button if action == glfw.PRESS else None
            state["last"] = glfw.get_cursor_pos(win)

        def on_scroll(win, dx, dy):
            state["zoom"] = float(np.clip(state["zoom"] * 1.1 ** dy, 0.3, 4.0))

        glfw.set_key_callback(window, on_key)
        glfw.set_mouse_button_callback(window, on_button)
        glfw.set_scroll_callback(window, on_scroll)
        shown = 0
        while not glfw.window_should_close(window) and (frames is None or shown < frames):
            glfw.poll_events()
            if state["drag"] is not None:
                x, y = glfw.get_cursor_pos(window)
                lx, ly = state["last"]
                state["last"] = (x, y)
                if state["drag"] == glfw.MOUSE_BUTTON_LEFT:
                    state["yaw"] -= 0.4 * (x - lx)
                    state["pitch"] = float(np.clip(state["pitch"] + 0.4 * (y - ly), -80, 80))
                else:
                    az, el = 0.01 * (x - lx), -0.01 * (y - ly)
                    L = state["light"]
                    rot_y = np.array([[np.cos(az), 0, np.sin(az)], [0, 1, 0], [-np.sin(az), 0, np.cos(az)]])
                    rot_x = np.array([[1, 0, 0], [0, np.cos(el), -np.sin(el)], [0, np.sin(el), np.cos(el)]])
                    L = rot_x @ rot_y @ L
                    state["light"] = L / np.linalg.norm(L)
            side = min(fw, fh) * 0.4 * state["zoom"]
            box = (fw / 2 - side / 2, fh * 0.45 - side / 2, fw / 2 + side / 2, fh * 0.45 + side / 2)
            camera = head_camera(fw, fh, head_center=style.head_center, head_radius=style.head_radius, head_box=box,
                                 yaw_deg=state["yaw"], pitch_deg=state["pitch"])
            lit = eqx.tree_at(lambda sh: sh.light_direction, shading, jnp.asarray(state["light"], jnp.float32))
            if state["physics"] is not None:
                parts, center, _ = next(state["physics"], (None, None, None))
                if parts is None:
                    state["physics"] = simulate(style, "sway", 2 * FPS, warmup=False)
                    parts, center, _ = next(state["physics"])
                renderer.render(parts, lit, camera, head_center=center, read=False)
            else:
                renderer.render(hair, lit, camera, read=False)
            ctx.screen.use()
            renderer.textures["composite"].use(location=0)
            present["composite"].value = 0
            quad.render(moderngl.TRIANGLES, vertices=3)
            if screenshot is not None and frames is not None and shown == frames - 1:
                from .io import save_png

                pixels = np.frombuffer(ctx.screen.read(components=3), np.uint8).reshape(fh, fw, 3)[::-1]
                save_png(screenshot, pixels / 255.0)
            glfw.swap_buffers(window)
            shown += 1
    finally:
        glfw.terminate()
    return 0
