"""The test session's crash hook (conftest.py): a test whose xdist worker dies is run again
alone, and that run decides its outcome. Run as a small pytest session of its own."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

DIES = '''
import os
import pytest

@pytest.mark.xdist_group("shared")
def test_worker_dies(tmp_path_factory):
    flag = os.environ["CRASH_FLAG"]
    if os.environ["CRASH_ALWAYS"] == "1" or not os.path.exists(flag):
        open(flag, "w").close()
        os.abort()
'''


@pytest.mark.parametrize("always", [False, True], ids=["once", "always"])
def test_a_crashed_test_is_decided_by_a_fresh_run_alone(tmp_path, always):
    shutil.copy(Path(__file__).with_name("conftest.py"), tmp_path / "conftest.py")
    (tmp_path / "test_dies.py").write_text(DIES)
    env = dict(__import__("os").environ, CRASH_FLAG=str(tmp_path / "crashed"), CRASH_ALWAYS=str(int(always)))
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-n", "2", "--dist", "loadgroup", "--max-worker-restart", "1",
                          "-p", "no:cacheprovider", "--rootdir", str(tmp_path), str(tmp_path)],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    out = run.stdout + run.stderr
    assert "run again alone in a fresh process" in out, out[-3000:]
    # (xdist may give the test to the worker that replaces the dead one as well: counts vary)
    summary = run.stdout.strip().splitlines()[-1]
    if always:
        assert run.returncode == 1 and "failed" in summary and "passed" not in summary, out[-3000:]
    else:
        assert run.returncode == 0 and "passed" in summary and "failed" not in summary, out[-3000:]
