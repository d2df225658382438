import os
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# One compile cache for the CLI runs the session starts (fits share compiled steps).
os.environ.setdefault("DIFFHAIR_CACHE", tempfile.mkdtemp(prefix="diffhair-test-xla-"))
# A size limit turns on JAX's file lock round the cache's reads and writes (it needs filelock):
# without it a worker can read an entry another process is still writing, and XLA aborts.
# Set in the environment, so the CLI runs the tests start lock it too.
os.environ.setdefault("JAX_COMPILATION_CACHE_MAX_SIZE", str(16 << 30))

import pytest  # noqa: E402

import diffhair.cli  # noqa: E402
from diffhair import build, template  # noqa: E402


@pytest.fixture(autouse=True, scope="session")
def _no_persistent_cache_in_the_test_process():
    """Only the CLI runs a test starts (each a process of its own) share the persistent cache;
    the test processes, which compile hundreds of programs each, keep theirs in memory: twice in
    CI XLA aborted serialising an executable for the cache in a test process (not reproduced
    alone), and writing every program costs time the suite does not win back."""
    patch = pytest.MonkeyPatch()
    patch.setattr(diffhair.cli, "_use_compile_cache", lambda: None)
    yield
    patch.undo()


@pytest.fixture(scope="session")
def long_model():
    style = template("long")
    return (style,) + build(style)


def pytest_collection_modifyitems(config, items):
    """Tests that share a module-scoped fixture (an expensive fit, compile or render) run on one
    xdist worker, so it is made once; all other tests are spread one by one (--dist loadgroup)."""
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        if info is None:
            continue
        shared = sorted(name for name in item.fixturenames
                        if any(d.scope == "module" for d in info.name2fixturedefs.get(name, ())))
        if shared:
            item.add_marker(pytest.mark.xdist_group(f"{item.module.__name__}:{shared[0]}"))
