"""diffhair.fit: fit a hairstyle to a drawing (SPEC 3). Installed from the repository's ``fit/``
folder as ``diffhair.fit``; the core package never imports it."""

from .batch import BatchInterrupted, BatchOptions, fit_many
from .options import FitOptions
from .run import FitInterrupted, FitResult, fit
from .target import Target, load_drawing, prepare_target

__all__ = ["BatchInterrupted", "BatchOptions", "FitInterrupted", "FitOptions", "FitResult", "Target", "fit", "fit_many",
           "load_drawing", "prepare_target"]
