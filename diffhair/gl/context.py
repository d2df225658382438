"""OpenGL contexts: headless through EGL (Mesa's llvmpipe on a CPU-only machine, the GPU's
driver elsewhere), or whatever context a window made current."""

from __future__ import annotations

from pathlib import Path

from ..errors import DiffhairError

#: The pipeline needs OpenGL 3.3 core (instancing, texture arrays, several render targets).
REQUIRED_GL = 330

_SHADERS = Path(__file__).with_name("shaders")


def headless_context():
    """A standalone OpenGL context with no window, through EGL."""
    try:
        import moderngl
    except ImportError as e:  # a broken install, not a user error: still one clear line
        raise DiffhairError(f"OpenGL: moderngl is not importable ({e})") from None
    try:
        return moderngl.create_context(standalone=True, backend="egl", require=REQUIRED_GL)
    except Exception as e:  # moderngl/glcontext raise plain Exceptions for a missing library
        raise DiffhairError(
            f"OpenGL: no headless EGL context ({str(e).splitlines()[0] if str(e) else type(e).__name__}); "
            "on Debian or Ubuntu install libegl1 and libgl1-mesa-dri") from None


_shared = None


def shared_context():
    """The process's one headless context, made on first use and kept: renderers made without a
    context share it, so making many (a test session, a batch of renders) neither leaks a
    context each (several MB with llvmpipe) nor creates and destroys driver state again."""
    global _shared
    if _shared is None:
        _shared = headless_context()
    return _shared


def shader_source(name: str, defines: dict | None = None) -> str:
    """A shader's GLSL with ``#include "file"`` lines replaced by that file (one level), the
    constants both renderers share (:func:`diffhair.constants.glsl_defines`) and ``defines``
    defined after the version line, and ``FRAGMENT_SHADER`` defined in fragment shaders."""
    from ..constants import glsl_defines

    lines = []
    for line in (_SHADERS / name).read_text().splitlines():
        if line.startswith("#version"):
            lines += [line, glsl_defines().rstrip("\n")] + [f"#define {k} {v}" for k, v in (defines or {}).items()]
            if name.endswith(".frag"):
                lines.append("#define FRAGMENT_SHADER")
        elif line.startswith("#include "):
            lines.append((_SHADERS / line.split('"')[1]).read_text())
        else:
            lines.append(line)
    return "\n".join(lines) + "\n"
