"""What tests do when a tool they need (a display server, a capability) is missing."""

import os

import pytest


def missing(reason: str) -> None:
    """Skip, except under .ci/run (DIFFHAIR_CI=1), which installs every such tool: there a
    missing one fails the test instead of letting it pass unseen."""
    if os.environ.get("DIFFHAIR_CI"):
        pytest.fail(f"{reason} (.ci/run should have installed it)")
    pytest.skip(reason)
