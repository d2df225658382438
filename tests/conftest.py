import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import pytest  # noqa: E402

from diffhair import build, template  # noqa: E402


@pytest.fixture(scope="session")
def long_model():
    style = template("long")
    return (style,) + build(style)
