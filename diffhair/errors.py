"""Errors a user can cause. The CLI prints them as one line and exits with code 2."""


class DiffhairError(ValueError):
    """Bad input: a file, a field or an argument that diffhair cannot use."""


class StyleError(DiffhairError):
    """A style file (or style dictionary) that does not validate; the message names the field."""
