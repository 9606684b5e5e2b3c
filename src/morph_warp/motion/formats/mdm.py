"""MDM's ``results.npy``: a pickled dict saved with ``np.save`` (read with the restricted unpickler).

Keys used:
- ``motion``: float (N, 22, 3, T) joint positions, metres, Y-up, HumanML3D joint order, where
  N = num_samples * num_repetitions, ordered repetition-major (row = rep * num_samples + sample).
- ``text``: list of N strings (the condition of each row); optional.
- ``lengths``: (N,) int, valid frames of each row (the rest is padding); optional (default T).
- ``num_samples``, ``num_repetitions``: ints; optional (default N samples, 1 repetition).
Other keys (``hint``, ...) are ignored. MDM's HumanML3D models run at 20 fps.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from morph_warp.errors import InputError
from morph_warp.motion.formats._common import check_array, check_fps, source_dict
from morph_warp.motion.formats.humanml3d import joints_from_yup
from morph_warp.motion.formats.safe_pickle import load_untrusted_npy
from morph_warp.motion.motion import Motion

DEFAULT_FPS = 20.0


def read(path, fps: float | None = None) -> list[Motion]:
    """Read every sample and repetition of an MDM ``results.npy``.

    Args:
        path: the file.
        fps: frame rate of the file (default 20).

    Returns:
        N Motions, joints (lengths[i], 22, 3) float32 Z-up metres; ``condition`` the row's text;
        ``name`` ``<stem>_sample<s>_rep<r>``; ``source`` adds ``sample``, ``repetition``, ``row``.
    """
    rate = check_fps(path, DEFAULT_FPS if fps is None else fps)
    data = load_untrusted_npy(path)
    if not isinstance(data, dict) or "motion" not in data:
        raise InputError(path, "not an MDM results file (expected a pickled dict with a 'motion' array)")
    motion = check_array(path, data["motion"], "motion", (None, 22, 3, None))
    rows, _, _, frames = motion.shape
    texts = _texts(path, data.get("text"), rows)
    lengths = _lengths(path, data.get("lengths"), rows, frames)
    samples, reps = _layout(data, rows)
    stem = Path(path).stem
    out = []
    for row in range(rows):
        rep, sample = divmod(row, samples)
        joints_yup = np.transpose(motion[row, :, :, : lengths[row]], (2, 0, 1))
        source = source_dict(path, "mdm", rate, sample=sample, repetition=rep, row=row, frames_in_file=frames)
        name = f"{stem}_sample{sample:02d}_rep{rep:02d}"
        out.append(joints_from_yup(path, joints_yup, rate, name, texts[row], source))
    return out


def _texts(path, text, rows: int) -> list[str]:
    if text is None:
        return [""] * rows
    if not isinstance(text, (list, tuple)) or len(text) != rows or not all(isinstance(t, str) for t in text):
        raise InputError(path, f"'text' must be a list of {rows} strings")
    return list(text)


def _lengths(path, lengths, rows: int, frames: int) -> list[int]:
    if lengths is None:
        return [frames] * rows
    a = np.asarray(lengths)
    if a.dtype.kind not in "iu" or a.shape != (rows,):
        raise InputError(path, f"'lengths' must be {rows} integers, got {a.dtype} {a.shape}")
    if np.any(a < 1) or np.any(a > frames):
        raise InputError(path, f"'lengths' must be between 1 and {frames}, got {a.tolist()}")
    return [int(n) for n in a]


def _layout(data: dict, rows: int) -> tuple[int, int]:
    """(num_samples, num_repetitions); falls back to (rows, 1) when absent or inconsistent."""
    try:
        samples = int(data.get("num_samples", rows))
        reps = int(data.get("num_repetitions", 1))
    except (TypeError, ValueError):
        return rows, 1
    if samples < 1 or reps < 1 or samples * reps != rows:
        return rows, 1
    return samples, reps
