"""Checkpoint durability: SHA-256 trailer, corrupted/truncated files fall back to the previous one, SIGKILL trials."""

import hashlib
import io
import random
import signal
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from morph_warp.assets import asset_path
from morph_warp.errors import InputError
from morph_warp.pipeline import checkpoint as ck

from _train_process import spawn_train, wait_until

SAMPLE = str(asset_path("samples/run_in_circle_results.npy"))
TINY = ["--motions", SAMPLE, "--worlds", "2", "--checkpoint-every", "1", "--ppo.steps-per-env", "4",
        "--vae.min-steps", "0", "--vae.epochs", "1"]


def _payload(i: int) -> dict:
    return {"format": ck.FORMAT, "format_version": ck.FORMAT_VERSION, "iteration": i,
            "w": torch.arange(4096, dtype=torch.float32) * i, "nested": {"names": ["a", "b"], "x": np.ones(3) * i}}


@pytest.fixture
def two(tmp_path):
    """A directory with checkpoint.pt (iteration 2) and checkpoint.prev.pt (iteration 1)."""
    ck.save_checkpoint(tmp_path, _payload(1))
    ck.save_checkpoint(tmp_path, _payload(2))
    return tmp_path


def _latest(directory):
    lines = []
    data, path = ck.load_latest(directory, warn=lines.append)
    return data, path, lines


def test_trailer_is_a_zip_comment_with_the_sha256_of_the_bytes_before_it(two):
    raw = (two / "checkpoint.pt").read_bytes()
    comment = zipfile.ZipFile(two / "checkpoint.pt").comment
    assert comment == raw[-ck.TRAILER_SIZE:] and comment.startswith(ck.TRAILER_MAGIC) and len(comment) == 82
    assert comment[len(ck.TRAILER_MAGIC):].decode() == hashlib.sha256(raw[:-ck.TRAILER_SIZE]).hexdigest()
    # still an ordinary torch.save archive
    data = torch.load(two / "checkpoint.pt", map_location="cpu", weights_only=True)
    assert data["iteration"] == 2 and torch.equal(data["w"], torch.arange(4096, dtype=torch.float32) * 2)
    data, path, lines = _latest(two)
    assert path.name == "checkpoint.pt" and data["iteration"] == 2 and lines == []
    assert sorted(p.name for p in two.iterdir()) == ["checkpoint.prev.pt", "checkpoint.pt"]


@pytest.mark.parametrize("keep", ["none", "one byte less", "no trailer", "half", "100 bytes"])
def test_truncated_checkpoint_is_detected_and_the_previous_is_used(two, keep):
    path = two / "checkpoint.pt"
    raw = path.read_bytes()
    n = {"none": 0, "one byte less": len(raw) - 1, "no trailer": len(raw) - ck.TRAILER_SIZE,
         "half": len(raw) // 2, "100 bytes": 100}[keep]
    path.write_bytes(raw[:n])
    with pytest.raises(ValueError, match="truncated") as info:
        ck.load_checkpoint(path)
    assert "\n" not in str(info.value)
    data, used, lines = _latest(two)
    assert used.name == "checkpoint.prev.pt" and data["iteration"] == 1
    assert len(lines) == 1 and "\n" not in lines[0] and lines[0].startswith(f"warning: {path}: ")
    assert "truncated" in lines[0]
    assert f"using the previous checkpoint {two / 'checkpoint.prev.pt'} (iteration 1)" in lines[0]


def test_bit_flips_anywhere_are_detected(two):
    path = two / "checkpoint.pt"
    raw = path.read_bytes()
    rng = random.Random(7)
    # the first bytes, the pickle, tensor data, the zip directory, the comment-length field, the digest
    positions = [0, 10, len(raw) // 2, len(raw) - ck.TRAILER_SIZE - 1, len(raw) - ck.TRAILER_SIZE - 2, len(raw) - 1]
    positions += [len(raw) - ck.TRAILER_SIZE + 3] + rng.sample(range(len(raw)), 24)  # the magic, anywhere
    for pos in positions:
        bad = bytearray(raw)
        bad[pos] ^= 1 << rng.randrange(8)
        path.write_bytes(bytes(bad))
        with pytest.raises(ValueError) as info:
            ck.load_checkpoint(path)
        assert any(w in str(info.value) for w in ("checksum", "unreadable", "truncated")), (pos, str(info.value))
        data, used, lines = _latest(two)
        assert used.name == "checkpoint.prev.pt" and data["iteration"] == 1 and len(lines) == 1, pos
        assert str(path) in lines[0]
    path.write_bytes(raw)
    assert _latest(two)[1].name == "checkpoint.pt"


def test_a_flip_in_tensor_data_reports_a_checksum_mismatch(two):
    path = two / "checkpoint.pt"
    raw = bytearray(path.read_bytes())
    pos = bytes(raw).index((torch.arange(4096, dtype=torch.float32) * 2).numpy()[1000:1004].tobytes())
    raw[pos] ^= 0x10
    path.write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="^checksum mismatch, the file is corrupted"):
        ck.load_checkpoint(path)


def test_both_bad_is_one_input_error_naming_both_files(two):
    (two / "checkpoint.pt").write_bytes((two / "checkpoint.pt").read_bytes()[:-1])
    raw = bytearray((two / "checkpoint.prev.pt").read_bytes())
    raw[len(raw) // 3] ^= 4
    (two / "checkpoint.prev.pt").write_bytes(bytes(raw))
    with pytest.raises(InputError) as info:
        ck.load_latest(two, warn=pytest.fail)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(f"{two}: no readable checkpoint: ")
    assert f"{two / 'checkpoint.pt'}: truncated" in msg and f"{two / 'checkpoint.prev.pt'}: " in msg
    # a bad checkpoint.pt and no previous one
    (two / "checkpoint.prev.pt").unlink()
    with pytest.raises(InputError, match="checkpoint.prev.pt: missing"):
        ck.load_latest(two)
    (two / "checkpoint.pt").unlink()
    with pytest.raises(FileNotFoundError):
        ck.load_latest(two)


def test_default_warning_goes_to_stderr_as_one_line(two, capsys):
    (two / "checkpoint.pt").write_bytes(b"garbage")
    data, used = ck.load_latest(two)
    err = capsys.readouterr().err
    assert used.name == "checkpoint.prev.pt" and err.count("\n") == 1 and err.startswith("warning: ")
    ck.load_latest(two)  # the same fallback again (train.py resolves the config, then loads): not repeated
    assert capsys.readouterr().err == ""


def test_files_without_a_trailer_still_load_and_foreign_ones_are_refused(tmp_path):
    torch.save(ck.to_plain(_payload(5)), tmp_path / "plain.pt")  # e.g. a slimmed policy export
    assert ck.load_checkpoint(tmp_path / "plain.pt")["iteration"] == 5
    buf = io.BytesIO()
    torch.save({"format": "other"}, buf)
    (tmp_path / "other.pt").write_bytes(buf.getvalue())
    with pytest.raises(ValueError, match="not a morph-warp training checkpoint"):
        ck.load_checkpoint(tmp_path / "other.pt")


# ---- SIGKILL trials -----------------------------------------------------------------------------------


def _wait(predicate, proc, log: Path, poll_s: float = 0.02) -> None:
    """``wait_until`` with these trials' timing: a 120 s limit, and polls fine enough to kill between checkpoints."""
    wait_until(predicate, proc, log, timeout_s=120.0, poll_s=poll_s)


def _writing(d: Path) -> bool:
    return any(p.name.startswith(".checkpoint.pt.") for p in d.iterdir())


def _assert_valid(d: Path) -> int:
    """checkpoint.pt (and checkpoint.prev.pt if present) verify and load; returns checkpoint.pt's iteration."""
    path = d / "checkpoint.pt"
    assert zipfile.ZipFile(path).comment.startswith(ck.TRAILER_MAGIC), "checkpoint.pt carries its checksum"
    data = ck.load_checkpoint(path)
    for key in ("runner", "vae", "env", "config", "env_steps"):
        assert key in data
    if (d / "checkpoint.prev.pt").exists():
        assert ck.load_checkpoint(d / "checkpoint.prev.pt")["iteration"] <= data["iteration"]
    latest, used, lines = _latest(d)
    assert used == path and lines == [] and latest["iteration"] == data["iteration"]
    assert data["iteration"] >= 1
    return int(data["iteration"])


def test_ten_sigkills_at_random_points_leave_a_valid_checkpoint_and_resume(tmp_path):
    rng = random.Random(20240610)
    resumed = 0
    for trial in range(10):
        d, log = tmp_path / f"run{trial}", tmp_path / f"run{trial}.log"
        proc = spawn_train([*TINY, "--out", str(d), "--iterations", "50"], log)
        _wait(lambda: (d / "checkpoint.pt").exists(), proc, log)
        if trial < 3:
            # mid-write: as soon as the next checkpoint's temporary file appears, after 0-40 ms
            _wait(lambda: _writing(d), proc, log, poll_s=0.002)
            time.sleep(rng.uniform(0.0, 0.04))
        elif trial == 9:
            # the last trial resumes from checkpoint.prev.pt: let a few checkpoints exist
            _wait(lambda: (d / "checkpoint.prev.pt").exists(), proc, log)
            time.sleep(rng.uniform(0.0, 1.0))
        else:
            time.sleep(rng.uniform(0.0, 1.5))
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
        assert proc.returncode == -signal.SIGKILL, log.read_text()
        killed_at = _assert_valid(d)

        if trial in (0, 9):
            start = killed_at
            if trial == 9:  # a corrupted checkpoint.pt: the resume warns and takes the previous one
                raw = bytearray((d / "checkpoint.pt").read_bytes())
                raw[len(raw) // 2] ^= 0x01
                (d / "checkpoint.pt").write_bytes(bytes(raw))
                start = ck.load_checkpoint(d / "checkpoint.prev.pt")["iteration"]
            rlog = tmp_path / f"resume{trial}.log"
            proc = spawn_train([*TINY, "--out", str(d), "--iterations", str(killed_at + 1), "--resume"], rlog)
            assert proc.wait(timeout=180) == 0, rlog.read_text()
            text = rlog.read_text()
            assert f"at iteration {start}" in text, text
            if trial == 9:
                warnings = [line for line in text.splitlines() if line.startswith("warning: ")]
                assert len(warnings) == 1 and "checksum mismatch" in warnings[0], text
                assert f"using the previous checkpoint {d / 'checkpoint.prev.pt'}" in warnings[0]
            assert _assert_valid(d) == killed_at + 1
            assert not [p.name for p in d.iterdir() if p.name.startswith(".")], "stale temporaries removed"
            resumed += 1
    assert resumed == 2


def test_a_corrupted_checkpoint_never_becomes_the_previous_one(two):
    (two / "checkpoint.pt").write_bytes(b"PK\x03\x04 torn")
    ck.save_checkpoint(two, _payload(3))
    assert ck.load_checkpoint(two / "checkpoint.pt")["iteration"] == 3
    assert ck.load_checkpoint(two / "checkpoint.prev.pt")["iteration"] == 1
    ck.save_checkpoint(two, _payload(4))
    assert ck.load_checkpoint(two / "checkpoint.prev.pt")["iteration"] == 3
