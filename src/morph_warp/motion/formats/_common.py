"""Checks and helpers shared by the format readers and writers.

Every problem with a user's file becomes ``morph_warp.errors.InputError(path, "one-line problem")``.
"""

from __future__ import annotations

from pathlib import Path

import tokenize
import zipfile

import numpy as np

from morph_warp.atomic import atomic_path
from morph_warp.errors import InputError
from morph_warp.motion.motion import Motion


def check_fps(path, fps) -> float:
    """A positive finite frame rate (frames per second) as float, else InputError."""
    try:
        value = float(fps)
    except (TypeError, ValueError):
        raise InputError(path, f"fps must be a positive number, got {fps!r}") from None
    if not np.isfinite(value) or value <= 0:
        raise InputError(path, f"fps must be a positive number, got {fps!r}")
    return value


def check_array(path, array, what: str, shape: tuple) -> np.ndarray:
    """Validate a numeric array against a shape pattern and return it as float64.

    Args:
        path: the file (for the message).
        array: the array read from the file.
        what: its name in the message ("joints", "poses", ...).
        shape: expected shape; ``None`` entries match any size, a tuple entry matches any of its
            sizes. The first axis is frames and must be at least 1.

    Raises:
        InputError: not numeric, wrong shape, zero frames, NaN or Inf.
    """
    a = np.asarray(array)
    if a.dtype.kind not in "fiu":
        raise InputError(path, f"{what} must be a numeric array, got dtype {a.dtype}")
    ok = a.ndim == len(shape)
    if ok:
        for size, want in zip(a.shape, shape):
            if want is None:
                continue
            if (size not in want) if isinstance(want, tuple) else (size != want):
                ok = False
    if not ok:
        pattern = "(" + ", ".join(_shape_word(w, i) for i, w in enumerate(shape)) + ")"
        raise InputError(path, f"{what} must have shape {pattern}, got {a.shape}")
    if a.shape[0] == 0:
        raise InputError(path, f"{what} has zero frames")
    if not np.all(np.isfinite(a)):
        bad = int(np.count_nonzero(~np.isfinite(a)))
        raise InputError(path, f"{what} contains {bad} NaN or Inf values")
    return a.astype(np.float64)


def _shape_word(want, axis: int) -> str:
    if want is None:
        return "T" if axis == 0 else "any"
    if isinstance(want, tuple):
        return "|".join(str(w) for w in want)
    return str(want)


def make_motion(path, **fields) -> Motion:
    """Construct a Motion, turning its validation errors into InputError."""
    try:
        return Motion(**fields)
    except ValueError as err:
        raise InputError(path, str(err)) from None


# what numpy raises for a damaged .npy/.npz besides ValueError: a corrupted header is parsed by
# Python's tokenizer (TokenError, SyntaxError), a broken archive by zipfile (BadZipFile, or RuntimeError
# for a member flagged encrypted or compressed by an unsupported method)
DAMAGED_FILE_ERRORS = (OSError, EOFError, zipfile.BadZipFile, SyntaxError, tokenize.TokenError, RuntimeError)


def load_numeric_npy(path) -> np.ndarray:
    """A plain (non-object) ``.npy`` array, read without pickle; InputError if unreadable."""
    try:
        return np.load(path, allow_pickle=False)
    except ValueError as err:
        if "allow_pickle" in str(err):
            raise InputError(path, "the array holds pickled objects where a numeric array was expected") from None
        raise InputError(path, f"unreadable or truncated .npy file ({err})") from None
    except DAMAGED_FILE_ERRORS as err:
        raise InputError(path, f"unreadable .npy file ({err})") from None


def atomic_write(path, write) -> Path:
    """Write a file atomically: ``write(fileobj)`` fills a temporary file in the same directory
    (created if missing), which then replaces ``path`` (``os.replace``, via
    ``morph_warp.atomic.atomic_path``), so readers never see a half-written file.

    Returns the final path.
    """
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            write(fh)
    return path


def source_dict(path, format_name: str, fps_in: float, **extra) -> dict:
    """The ``Motion.source`` metadata every reader fills: path, format, fps_in, plus extras."""
    return {"path": str(path), "format": format_name, "fps_in": float(fps_in), **extra}
