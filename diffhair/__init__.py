"""diffhair: fit 3D stylized cartoon hair to a 2D drawing by differentiable rendering."""

__version__ = "0.1.0"

from .camera import Camera as Camera
from .camera import head_camera as head_camera
from .errors import DiffhairError as DiffhairError
from .errors import StyleError as StyleError
from .model import HairLayout as HairLayout
from .model import HairParams as HairParams
from .model import ShadingParams as ShadingParams
from .model import build as build
from .model import particles as particles
from .style import Style as Style
from .style import load_style as load_style
from .style import save_style as save_style
from .templates import template as template
