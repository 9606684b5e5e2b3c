"""Training checkpoints: one file that ``torch.load(path, weights_only=True)`` reads, written atomically
and carrying its own SHA-256 checksum.

``DIR/checkpoint.pt`` is always a complete file: the new checkpoint is written and fsynced under a
temporary name beside it and renamed over it, and the one it replaces is kept as
``DIR/checkpoint.prev.pt`` (hard-linked before the rename, so there is no moment without a
``checkpoint.pt``). A process killed at any point leaves the last complete checkpoint in place.

Checksum (no side file; the file stays an ordinary ``torch.save`` zip archive): the archive's
end-of-central-directory record gets a zip *archive comment* of :data:`TRAILER_SIZE` (82) bytes,
``b"morph-warp-sha256:"`` followed by the 64 lowercase hex digits of the SHA-256 of every byte
before the comment (that is, the ``torch.save`` output with the comment-length field of its last
22-byte record set to 82). Zip readers, ``torch.load`` included, skip archive comments, so the file
loads with ``torch.load`` as before. :func:`load_checkpoint` recomputes the digest from the same
open file before it unpickles anything: a bit flipped anywhere before the comment gives a checksum
mismatch; a truncated file has an incomplete trailer, or none and no archive end record (which
``torch.load`` refuses). A file whose archive declares no trailer (one written by plain ``torch.save``, e.g. a slimmed export of a policy) is still read,
unverified; it must then load with ``torch.load`` as it is.

Contents (the keys :func:`morph_warp.pipeline.train.train` writes; all values plain: tensors on the
CPU, dicts, lists, tuples, str, numbers, bools, None):
    ``format`` ("morph-warp-train"), ``format_version`` (1), ``iteration``, ``env_steps``, ``seed``,
    ``runner`` (the PPO runner's state: policy and critic weights, optimiser, observation normaliser),
    ``vae`` (``state_dict`` and ``config`` of the Motion VAE), ``env`` (``weights`` (C,) float32
    hard-negative sampling weights, ``clip_names``), ``config`` (the resolved train/env/ppo/vae configs
    as plain dicts), ``versions`` (package and dependency versions), ``torch_rng`` (CPU RNG state).
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.metadata
import os
import platform
import shutil
import sys
from pathlib import Path

import numpy as np
import torch

from morph_warp.atomic import atomic_path
from morph_warp.errors import InputError

CHECKPOINT_NAME = "checkpoint.pt"
PREVIOUS_NAME = "checkpoint.prev.pt"
FORMAT = "morph-warp-train"
FORMAT_VERSION = 1
TRAILER_MAGIC = b"morph-warp-sha256:"
TRAILER_SIZE = len(TRAILER_MAGIC) + 64  # the zip archive comment: magic + hex digest
_EOCD_SIGNATURE = b"PK\x05\x06"  # zip end-of-central-directory record (22 bytes without a comment)
_EOCD_SIZE = 22
_CHUNK = 1 << 20

# distributions whose versions go into every checkpoint
_DISTRIBUTIONS = ("morph-warp", "torch", "warp-lang", "newton", "mujoco", "mujoco-warp", "numpy", "rerun-sdk")


def package_versions() -> dict[str, str]:
    """{distribution name: installed version} of morph-warp and its main dependencies, plus ``python``."""
    out = {"python": platform.python_version()}
    for name in _DISTRIBUTIONS:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def to_plain(value):
    """``value`` with tensors detached onto the CPU and numpy arrays/scalars turned into tensors/numbers.

    Raises:
        TypeError: for anything ``torch.load(weights_only=True)`` would refuse (objects, functions...).
    """
    if isinstance(value, torch.Tensor):
        return value.detach().cpu().clone()
    if isinstance(value, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(value).copy())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {k: to_plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [to_plain(v) for v in value]
    if isinstance(value, tuple):
        return tuple(to_plain(v) for v in value)
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise TypeError(f"checkpoint values must be tensors, containers, str or numbers; got {type(value).__name__}")


def _fsync_directory(directory: Path) -> None:
    with contextlib.suppress(OSError, AttributeError):  # not every platform can open a directory
        fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _keep_previous(path: Path, previous: Path) -> None:
    """Make ``previous`` a copy of ``path`` (a hard link where the filesystem has them), atomically."""
    with atomic_path(previous) as tmp:
        os.unlink(tmp)
        try:
            os.link(path, tmp)
        except OSError:
            shutil.copyfile(path, tmp)


def _sha256_of_prefix(fh, size: int) -> str:
    """Hex SHA-256 of the first ``size`` bytes of the open binary file ``fh`` (moves its position)."""
    digest = hashlib.sha256()
    fh.seek(0)
    left = size
    while left > 0:
        block = fh.read(min(_CHUNK, left))
        if not block:
            break
        digest.update(block)
        left -= len(block)
    return digest.hexdigest()


def _append_checksum(fh) -> None:
    """Turn the ``torch.save`` archive in the open ``w+b`` file ``fh`` into one with the checksum comment."""
    end = fh.seek(0, os.SEEK_END)
    fh.seek(end - _EOCD_SIZE)
    record = fh.read(_EOCD_SIZE)
    if len(record) != _EOCD_SIZE or record[:4] != _EOCD_SIGNATURE or record[-2:] != b"\x00\x00":
        raise RuntimeError("torch.save did not end the checkpoint with a plain zip end record; cannot add the checksum")
    fh.seek(end - 2)
    fh.write(TRAILER_SIZE.to_bytes(2, "little"))
    fh.flush()
    digest = _sha256_of_prefix(fh, end)
    fh.seek(end)
    fh.write(TRAILER_MAGIC + digest.encode("ascii"))


def _is_sound(path: Path) -> bool:
    """Whether ``path`` carries a checksum trailer that matches (reads the whole file)."""
    try:
        with open(path, "rb") as fh:
            return _verify(fh)
    except (OSError, ValueError):
        return False


def save_checkpoint(directory, payload: dict) -> Path:
    """Write ``payload`` to ``directory/checkpoint.pt`` atomically with its checksum, keeping the old one as
    ``checkpoint.prev.pt`` (see the module docstring for the file layout). A ``checkpoint.pt`` that fails
    its checksum (or has none) does not replace ``checkpoint.prev.pt``: after a run resumed from the
    previous checkpoint, that one stays the fallback.

    Args:
        directory: output folder (created if missing).
        payload: a dict of plain values (see :func:`to_plain`; tensors may be on any device).

    Returns:
        The checkpoint path.
    """
    directory = Path(directory)
    path = directory / CHECKPOINT_NAME
    data = to_plain(payload)
    with atomic_path(path) as tmp:
        with open(tmp, "w+b") as fh:
            torch.save(data, fh)
            fh.flush()
            _append_checksum(fh)
            fh.flush()
            os.fsync(fh.fileno())
        if path.exists() and _is_sound(path):
            _keep_previous(path, directory / PREVIOUS_NAME)
    _fsync_directory(directory)
    return path


def remove_stale_temporaries(directory) -> list[Path]:
    """Delete temporary checkpoint files a killed process left in ``directory``; returns them."""
    stale = [p for name in (CHECKPOINT_NAME, PREVIOUS_NAME) for p in Path(directory).glob(f".{name}.*") if p.is_file()]
    for p in stale:
        with contextlib.suppress(FileNotFoundError):
            p.unlink()
    return stale


def _verify(fh) -> bool:
    """Check the checksum trailer of the open checkpoint file ``fh``.

    The archive's end record is looked for in the file's last bytes: a comment length of
    :data:`TRAILER_SIZE`, or a comment starting with :data:`TRAILER_MAGIC`, marks a checksummed file,
    which must then end with the whole trailer (the digest covers the comment-length field).

    Returns:
        True when the file carries a trailer and it matches; False when its archive declares no
        trailer (plain ``torch.save``) or no end record is found (torch.load then judges it).

    Raises:
        ValueError: the trailer is cut short or its digest does not match the bytes before it.
    """
    end = fh.seek(0, os.SEEK_END)
    tail_size = min(end, _EOCD_SIZE + TRAILER_SIZE)
    fh.seek(end - tail_size)
    tail = fh.read(tail_size)
    at = tail.rfind(_EOCD_SIGNATURE)
    if at < 0 or at + _EOCD_SIZE > len(tail):
        return False
    comment_size = int.from_bytes(tail[at + 20:at + 22], "little")
    trailer = tail[at + _EOCD_SIZE:]
    if comment_size != TRAILER_SIZE and not trailer.startswith(TRAILER_MAGIC):
        return False
    if len(trailer) < TRAILER_SIZE:
        raise ValueError(f"truncated: its checksum trailer has {len(trailer)} of {TRAILER_SIZE} bytes")
    if len(trailer) > TRAILER_SIZE:
        raise ValueError(f"corrupted: {len(trailer) - TRAILER_SIZE} unexpected bytes after its checksum trailer")
    if not trailer.startswith(TRAILER_MAGIC):
        raise ValueError("checksum trailer damaged, the file is corrupted")
    expected = trailer[len(TRAILER_MAGIC):].decode("ascii", "replace")
    actual = _sha256_of_prefix(fh, end - TRAILER_SIZE)
    if actual != expected:
        raise ValueError(f"checksum mismatch, the file is corrupted (sha256 {actual[:12]}..., "
                         f"its trailer says {expected[:12]}...)")
    return True


def _first_line(err: BaseException) -> str:
    text = str(err).strip()
    return f"{type(err).__name__}: {text.splitlines()[0]}" if text else type(err).__name__


def load_checkpoint(path) -> dict:
    """Read a checkpoint file onto the CPU with ``weights_only=True`` after verifying its checksum.

    The file's SHA-256 trailer (module docstring) is checked before anything is unpickled; a file
    without one (plain ``torch.save``) is read unverified. Then its format tag is checked.

    Raises:
        ValueError: one line saying what is wrong: checksum mismatch (corrupted), unreadable archive
            (truncated or corrupted), not a morph-warp training checkpoint, or a newer format version.
        OSError: the file cannot be opened or read.
    """
    with open(path, "rb") as fh:
        verified = _verify(fh)
        fh.seek(0)
        try:
            data = torch.load(fh, map_location="cpu", weights_only=True)
        except Exception as err:  # torch.load's errors for torn or foreign files vary by version
            state = "its checksum matched but" if verified else "(truncated or corrupted): no checksum trailer, and"
            raise ValueError(f"unreadable checkpoint {state} torch.load failed ({_first_line(err)})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ValueError("not a morph-warp training checkpoint")
    if int(data.get("format_version", 0)) > FORMAT_VERSION:
        raise ValueError(f"checkpoint format version {data['format_version']} is newer than this morph-warp reads ({FORMAT_VERSION})")
    return data


_REPORTED: set[str] = set()  # fallback lines already printed by this process (a caller may load twice)


def _warn_stderr(message: str) -> None:
    if message not in _REPORTED:
        _REPORTED.add(message)
        print(message, file=sys.stderr, flush=True)


def load_latest(directory, warn=None) -> tuple[dict, Path]:
    """The checkpoint in ``directory``: ``checkpoint.pt``, or ``checkpoint.prev.pt`` if the former is
    missing, corrupted or truncated (checked by :func:`load_checkpoint`).

    Args:
        directory: a training output folder.
        warn: called with one line when the previous checkpoint is used instead (names the bad file,
            why, and the file used); default: the line goes to stderr, once per process for the same line.

    Returns:
        (checkpoint dict, the path it came from).

    Raises:
        FileNotFoundError: neither file exists.
        InputError: no readable checkpoint; its one-line message names each file and what is wrong with it.
    """
    directory = Path(directory)
    warn = _warn_stderr if warn is None else warn
    candidates = [directory / CHECKPOINT_NAME, directory / PREVIOUS_NAME]
    if not any(p.exists() for p in candidates):
        raise FileNotFoundError(directory / CHECKPOINT_NAME)
    problems = []
    for p in candidates:
        if not p.exists():
            problems.append(f"{p}: missing")
            continue
        try:
            data = load_checkpoint(p)
        except (OSError, ValueError) as err:
            problems.append(f"{p}: {str(err).splitlines()[0] if str(err) else type(err).__name__}")
            continue
        if problems:
            warn(f"warning: {problems[0]}; using the previous checkpoint {p} (iteration {data.get('iteration')})")
        return data, p
    raise InputError(directory, "no readable checkpoint: " + "; ".join(problems))
