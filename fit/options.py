"""What a fit is asked to do (:class:`FitOptions`), and the fingerprint that ties a checkpoint to
one drawing, one set of options and one version of the code."""

from __future__ import annotations

import functools
import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from diffhair.errors import DiffhairError
from diffhair.style import Style, style_to_dict
from diffhair.templates import TEMPLATES

from .head import BODIES


@dataclass
class FitOptions:
    mode: str = "color"
    head_box: tuple[float, float, float, float] | None = None  # drawing pixels; None: default framing
    template: str = "auto"  # a template name, or "auto"
    init: Style | None = None  # start from this style instead of a template
    steps: int = 150
    size: int = 256  # working resolution (longer side)
    seed: int = 0
    refine: bool = True  # Levenberg-Marquardt on the shading after Adam
    trim: bool = True  # cut back strand tips the drawing does not show (fit/trim.py)
    weights: dict = field(default_factory=dict)  # overrides of optimise.WEIGHTS
    hair_mask: str | None = None  # a user's hair mask (PNG, white = hair) instead of the segmentation's
    hair_layers: tuple[str, ...] = ()  # names of the hair layers of a PSD/ORA drawing (default: by name)
    head: str = "face"  # face: the head sphere fills the face box; cranium: fit/head.py's skull and tilt
    body: str = "none"  # none; bust: a neck and shoulders under the head; auto: the bust where drawn (fit/head.py)
    grow: bool = True  # lay strands the silhouette does not need along drawn hair nothing covers (fit/grow.py)

    def check(self) -> None:
        """DiffhairError, naming the option, for a value no fit takes."""
        if self.mode not in ("color", "lines"):
            raise DiffhairError(f"--mode {self.mode}: expected color or lines")
        if self.steps < 1 or self.steps > 100_000:
            raise DiffhairError(f"--steps {self.steps}: expected 1 to 100000")
        if not 32 <= self.size <= 2048:
            raise DiffhairError(f"--size {self.size}: expected 32 to 2048 working pixels")
        if self.template != "auto" and self.template not in TEMPLATES:
            raise DiffhairError(f"--template {self.template}: expected auto or one of {', '.join(TEMPLATES)}")
        if self.body not in BODIES:
            raise DiffhairError(f"--body {self.body}: expected one of {', '.join(BODIES)}")
        if not 0 <= self.seed < 2**32:
            raise DiffhairError(f"--seed {self.seed}: expected 0 to {2**32 - 1}")

    def fingerprint(self, drawing: bytes) -> dict:
        # Not ``steps``: a fit resumes with more steps than it was started with (fit/run.py's
        # ``planned``), so the checkpoint records its own.
        d = {k: v for k, v in asdict(self).items() if k not in ("init", "steps")}
        d["init"] = hashlib.sha256(json.dumps(style_to_dict(self.init)).encode()).hexdigest() if self.init else None
        d["drawing"] = hashlib.sha256(drawing).hexdigest()
        d["head_box"] = list(self.head_box) if self.head_box else None
        d["hair_layers"] = list(self.hair_layers)
        if self.hair_mask:  # the mask's pixels, not its name
            d["hair_mask"] = hashlib.sha256(Path(self.hair_mask).read_bytes()).hexdigest()
        d["code"] = code_version()
        return d


@functools.cache
def code_version() -> str:
    """diffhair's version and a hash of the source it runs (the package and its fit): a
    checkpoint resumes only under the code that wrote it, as the resumed fit must be the
    uninterrupted one bit for bit."""
    import diffhair

    return f"{diffhair.__version__}+{source_hash(Path(diffhair.__file__).parent, Path(__file__).parent)}"


def source_hash(*folders: Path) -> str:
    """A short hash of the Python and GLSL files under ``folders`` (names and contents)."""
    h = hashlib.sha256()
    for folder in folders:
        for path in sorted(folder.rglob("*")):
            if path.suffix in (".py", ".glsl", ".vert", ".frag") and path.is_file():
                h.update(path.relative_to(folder).as_posix().encode() + b"\0" + path.read_bytes())
    return h.hexdigest()[:12]
