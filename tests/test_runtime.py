"""diffhair.runtime: the allocator setting that spares XLA's CPU runtime a page fault on every
page of every temporary buffer, on every call (docs/performance.md)."""

import os
import subprocess
import sys

import pytest

_FAULTS = """
import resource, sys
import numpy as np
from diffhair.runtime import keep_freed_memory
took = keep_freed_memory()
np.ones(1 << 24, np.float32)  # 64 MB, allocated, touched and freed once first
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(5):
    np.ones(1 << 24, np.float32)
print(int(took), resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _faults(malloc: str) -> tuple[bool, int]:
    env = {**os.environ, "DIFFHAIR_MALLOC": malloc}
    out = subprocess.run([sys.executable, "-c", _FAULTS], env=env, capture_output=True, text=True, check=True)
    took, faults = out.stdout.split()
    return took == "1", int(faults)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_large_buffers_freed_and_allocated_again_take_no_new_pages():
    took, kept = _faults("")
    off, system = _faults("system")
    assert took and not off
    # glibc's default: each 64 MB buffer is a fresh mmap, faulted in page by page (numpy asks for
    # huge pages, so fewer faults than 4 KB pages would take); kept, the heap's pages serve again.
    assert system > 500, system
    assert kept < system / 20, (kept, system)
