"""The differentiable JAX renderer."""

from .pipeline import Layers as Layers
from .pipeline import RenderConfig as RenderConfig
from .pipeline import Renderer as Renderer
from .pipeline import Sharpness as Sharpness
from .pipeline import overflow as overflow
from .pipeline import render_layers as render_layers
