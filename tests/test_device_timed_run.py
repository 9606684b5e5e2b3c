"""benchmarks/device_timed_run.sh: a kept checkpoint's parts, carried over two calls, joined for the resume, and the
latest checkpoint split back.

Run with ``DRY=1`` (``sweep_and_refine.sh`` prints its arms and trains nothing), a no-op unpack script and no
install, so only the wrapper's own file handling is exercised."""

import os
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "device_timed_run.sh"


def _run(tmp_path, *args, carried="none", **extra):
    env = {**os.environ, "HOME": str(tmp_path / "home"), "OUT": str(tmp_path / "out"), "UNPACK": str(tmp_path / "noop.sh"),
           "DATA": str(tmp_path / "data"), "CARRIED": str(tmp_path / carried), "INSTALL": "0", "DRY": "1", **extra}
    if "ARM" not in extra:
        env.pop("ARM", None)  # the caller's own ARM must not reach the script
    return subprocess.run(["bash", str(SCRIPT), *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)


def test_bad_arguments_exit_2(tmp_path):
    for args in ((), ("start", "5"), ("wait",), ("keep", "x"), ("go", "1", "2")):
        done = _run(tmp_path, *args)
        assert done.returncode == 2 and done.stderr.startswith("usage:")


def test_parts_kept_over_two_calls_become_the_resumed_checkpoint_and_come_back_split(tmp_path):
    (tmp_path / "noop.sh").write_text("true\n")
    for sub in ("mdm_dance", "mdm_text"):
        (tmp_path / "data" / sub).mkdir(parents=True)
    first, second = tmp_path / "call1" / "run", tmp_path / "call2" / "run"
    first.mkdir(parents=True)
    second.mkdir(parents=True)
    blob = os.urandom(40_000)
    (first / "ckpt_00").write_bytes(blob[:25_000])  # the first call carries one part ...
    (second / "ckpt_01").write_bytes(blob[25_000:])  # ... the starting call the other and the run's files
    (second / "history.jsonl").write_text('{"iteration": 1}\n')
    (second / "log.txt").write_text("it 1\n")
    (tmp_path / "out").mkdir()
    kept = _run(tmp_path, "keep", carried="call1")
    assert kept.returncode == 0 and "./run/ckpt_00" in kept.stdout
    assert not (tmp_path / "home" / "w").exists()  # keep starts nothing
    done = _run(tmp_path, "start", "1", "30", carried="call2")
    assert done.returncode == 0, done.stdout + done.stderr
    run = tmp_path / "home" / "w" / "runs" / "base"
    assert (run / "checkpoint.pt").read_bytes() == blob
    assert (run / "history.jsonl").read_text() == '{"iteration": 1}\n'
    log = (tmp_path / "home" / "w" / "run.log").read_text()
    assert "base= --checkpoint-every 40 --eval-every 100" in log  # the default evaluation period reached the sweep
    parts = sorted((tmp_path / "out").glob("ckpt_*"))
    assert parts and b"".join(p.read_bytes() for p in parts) == blob
    # a later wait call is not given the start's NAME: the ended sweep's table still comes back
    (tmp_path / "home" / "o").mkdir(parents=True, exist_ok=True)
    (tmp_path / "home" / "o" / "train_sweep_named_p2.json").write_text("{}")
    waited = _run(tmp_path, "wait", "5")
    assert waited.returncode == 0, waited.stdout + waited.stderr
    assert (tmp_path / "out" / "train_sweep_named_p2.json").read_text() == "{}"


def test_a_wait_follows_the_arm_its_start_was_given(tmp_path):
    (tmp_path / "noop.sh").write_text("true\n")
    for sub in ("mdm_dance", "mdm_text"):
        (tmp_path / "data" / sub).mkdir(parents=True)
    (tmp_path / "out").mkdir()
    started = _run(tmp_path, "start", "1", "30", ARM="bf16")
    assert started.returncode == 0, started.stdout + started.stderr
    run = tmp_path / "home" / "w" / "runs" / "bf16"
    (run / "checkpoint.pt").write_bytes(b"weights")  # what the run would have written by the wait
    (run / "log.txt").write_text("it 9\n")
    waited = _run(tmp_path, "wait", "5")  # not given ARM, as in the twenty-eighth session's call
    assert waited.returncode == 0, waited.stdout + waited.stderr
    assert b"".join(p.read_bytes() for p in sorted((tmp_path / "out").glob("ckpt_*"))) == b"weights"
    assert (tmp_path / "out" / "log.txt").read_text() == "it 9\n"
