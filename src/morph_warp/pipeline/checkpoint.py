"""Training checkpoints: one file that ``torch.load(path, weights_only=True)`` reads, written atomically.

``DIR/checkpoint.pt`` is always a complete file: the new checkpoint is written and fsynced under a
temporary name beside it and renamed over it, and the one it replaces is kept as
``DIR/checkpoint.prev.pt`` (hard-linked before the rename, so there is no moment without a
``checkpoint.pt``). A process killed at any point leaves the last complete checkpoint in place.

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
import importlib.metadata
import os
import platform
import shutil
from pathlib import Path

import numpy as np
import torch

from morph_warp.atomic import atomic_path

CHECKPOINT_NAME = "checkpoint.pt"
PREVIOUS_NAME = "checkpoint.prev.pt"
FORMAT = "morph-warp-train"
FORMAT_VERSION = 1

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


def save_checkpoint(directory, payload: dict) -> Path:
    """Write ``payload`` to ``directory/checkpoint.pt`` atomically, keeping the old one as ``checkpoint.prev.pt``.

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
        with open(tmp, "wb") as fh:
            torch.save(data, fh)
            fh.flush()
            os.fsync(fh.fileno())
        if path.exists():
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


def load_checkpoint(path) -> dict:
    """Read a checkpoint file onto the CPU with ``weights_only=True``; checks its format tag.

    Raises:
        ValueError: the file is not a morph-warp training checkpoint (or of a newer format version).
        Whatever ``torch.load`` raises for an unreadable file.
    """
    data = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ValueError("not a morph-warp training checkpoint")
    if int(data.get("format_version", 0)) > FORMAT_VERSION:
        raise ValueError(f"checkpoint format version {data['format_version']} is newer than this morph-warp reads ({FORMAT_VERSION})")
    return data


def load_latest(directory) -> tuple[dict, Path]:
    """The checkpoint in ``directory``: ``checkpoint.pt``, or ``checkpoint.prev.pt`` if the former is unreadable.

    Returns:
        (checkpoint dict, the path it came from).

    Raises:
        FileNotFoundError: neither file exists.
        ValueError: no readable checkpoint (the message names the files and why).
    """
    directory = Path(directory)
    candidates = [directory / CHECKPOINT_NAME, directory / PREVIOUS_NAME]
    if not any(p.exists() for p in candidates):
        raise FileNotFoundError(directory / CHECKPOINT_NAME)
    problems = []
    for p in candidates:
        if not p.exists():
            continue
        try:
            return load_checkpoint(p), p
        except Exception as err:  # any unreadable file: try the previous one
            problems.append(f"{p.name}: {err}".replace("\n", " "))
    raise ValueError("; ".join(problems))
