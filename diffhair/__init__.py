"""diffhair: fit 3D stylized cartoon hair to a 2D drawing by differentiable rendering."""

__version__ = "0.1.0"

# The public names load on first use (PEP 562): ``import diffhair.cli`` must not import JAX, so
# that the command line answers --help and bad arguments at once and has its Ctrl-C handling in
# place before the heavy imports begin.
_EXPORTS = {
    "Camera": "camera", "head_camera": "camera",
    "DiffhairError": "errors", "StyleError": "errors",
    "HairLayout": "model", "HairParams": "model", "ShadingParams": "model", "build": "model", "particles": "model",
    "Style": "style", "load_style": "style", "save_style": "style",
    "template": "templates",
}
__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'diffhair' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
