"""benchmarks/detached.sh: a command started in its own process session, waited for in later calls."""

import os
import subprocess
import time
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "detached.sh"


def _run(*args, cwd):
    return subprocess.run(["bash", str(SCRIPT), *args], cwd=cwd, capture_output=True, text=True, timeout=60)


def test_start_then_wait_until_it_ends(tmp_path):
    (tmp_path / "extra.txt").write_text("the run's own log\n")
    start = _run("start", "job.log", "bash", "-c", "echo first; sleep 8; echo second; exit 4", cwd=tmp_path)
    assert start.returncode == 0 and "started pid" in start.stdout
    again = _run("start", "job.log", "true", cwd=tmp_path)
    assert again.returncode == 2 and "still running" in again.stderr  # one command per log
    early = _run("wait", "job.log", "0", cwd=tmp_path)
    assert early.returncode == 3 and "still running" in early.stdout
    t = time.time()
    done = _run("wait", "job.log", "30", "extra.txt", cwd=tmp_path)
    assert done.returncode == 0 and time.time() - t < 20
    assert "second" in done.stdout and "exit 4" in done.stdout and "the run's own log" in done.stdout


def test_a_command_killed_with_its_wrapper_is_reported(tmp_path):
    assert _run("start", "job.log", "sleep", "30", cwd=tmp_path).returncode == 0
    pid = int((tmp_path / "job.log.pid").read_text())
    # `start` returns as soon as the wrapper is forked: wait until it leads its own process group (setsid has run;
    # on a loaded machine that took longer than the kill below, which then found no such group)
    deadline = time.time() + 10
    while time.time() < deadline and os.getpgid(pid) != pid:
        time.sleep(0.05)
    subprocess.run(["kill", "-9", "--", f"-{pid}"], check=True)  # its whole process session
    time.sleep(1)
    gone = _run("wait", "job.log", "5", cwd=tmp_path)
    assert gone.returncode == 1 and "without its exit line" in gone.stderr


def test_bad_use_exits_2(tmp_path):
    assert _run("wait", "none.log", "5", cwd=tmp_path).returncode == 2  # nothing started with this log
    assert _run("wait", "none.log", "soon", cwd=tmp_path).returncode == 2
    assert _run("go", "x.log", "true", cwd=tmp_path).returncode == 2
