"""``morph-warp train`` in a child process for the tests that kill or interrupt it."""

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest


def spawn_train(argv, log: Path) -> subprocess.Popen:
    """Start ``morph-warp train *argv`` with unbuffered output written to ``log``."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    with open(log, "w") as fh:
        return subprocess.Popen([sys.executable, "-m", "morph_warp", "train", *argv], stdout=fh,
                                stderr=subprocess.STDOUT, env=env)


def wait_until(predicate, proc: subprocess.Popen, log: Path, timeout_s: float = 240.0, poll_s: float = 0.05) -> None:
    """Poll ``predicate()`` every ``poll_s`` seconds; fail the test, with the log, if the run exits first or
    ``timeout_s`` passes (the run is then killed)."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if proc.poll() is not None:
            pytest.fail(f"training exited early ({proc.returncode}):\n{log.read_text()}")
        if time.monotonic() > deadline:
            proc.kill()
            proc.wait()
            pytest.fail(f"timed out:\n{log.read_text()}")
        time.sleep(poll_s)
