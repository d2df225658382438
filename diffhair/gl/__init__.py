"""The real-time OpenGL renderer (moderngl): the paper's GPU pipeline, headless or in a window."""

from .context import headless_context as headless_context
from .context import shared_context as shared_context
from .renderer import GLRenderer as GLRenderer
