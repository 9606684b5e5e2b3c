"""benchmarks/device_timed_run.sh: a kept checkpoint's parts joined for the resume and the latest one split back.

Run with ``DRY=1`` (``sweep_and_refine.sh`` prints its arms and trains nothing), a no-op unpack script and no
install, so only the wrapper's own file handling is exercised."""

import os
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "device_timed_run.sh"


def _run(tmp_path, *args):
    env = {**os.environ, "HOME": str(tmp_path / "home"), "OUT": str(tmp_path / "out"), "UNPACK": str(tmp_path / "noop.sh"),
           "DATA": str(tmp_path / "data"), "KEEP": str(tmp_path / "keep"), "INSTALL": "0", "DRY": "1"}
    return subprocess.run(["bash", str(SCRIPT), *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)


def test_bad_arguments_exit_2(tmp_path):
    for args in ((), ("start", "5"), ("wait",), ("go", "1", "2")):
        done = _run(tmp_path, *args)
        assert done.returncode == 2 and done.stderr.startswith("usage:")


def test_kept_parts_become_the_resumed_checkpoint_and_come_back_split(tmp_path):
    (tmp_path / "noop.sh").write_text("true\n")
    for sub in ("mdm_dance", "mdm_text"):
        (tmp_path / "data" / sub).mkdir(parents=True)
    keep = tmp_path / "keep" / "run"
    keep.mkdir(parents=True)
    blob = os.urandom(40_000)
    (keep / "ckpt_00").write_bytes(blob[:25_000])
    (keep / "ckpt_01").write_bytes(blob[25_000:])
    (keep / "history.jsonl").write_text('{"iteration": 1}\n')
    (keep / "log.txt").write_text("it 1\n")
    (tmp_path / "out").mkdir()
    done = _run(tmp_path, "start", "1", "30")
    assert done.returncode == 0, done.stdout + done.stderr
    run = tmp_path / "home" / "w" / "runs" / "base"
    assert (run / "checkpoint.pt").read_bytes() == blob
    assert (run / "history.jsonl").read_text() == '{"iteration": 1}\n'
    log = (tmp_path / "home" / "w" / "run.log").read_text()
    assert "base= --checkpoint-every 40 --eval-every 100" in log  # the default evaluation period reached the sweep
    parts = sorted((tmp_path / "out").glob("ckpt_*"))
    assert parts and b"".join(p.read_bytes() for p in parts) == blob
