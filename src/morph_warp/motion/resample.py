"""Resampling a motion to another frame rate, keeping its duration.

A clip of T frames at f_in lasts T / f_in seconds; resampled to f_out it has
T' = max(1, round(T * f_out / f_in)) frames at times t'_i = i / f_out. Each new frame interpolates
the two source frames around its time (source frame k sits at k / f_in): linearly for joint
positions and the root translation, by slerp for the local rotations. Times past the last source
frame hold the last frame.
"""

from __future__ import annotations

import numpy as np

from morph_warp.motion import quat
from morph_warp.motion.motion import Motion


def sample_points(frame_count: int, fps_in: float, fps_out: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Source frame pairs and blend weights of a duration-keeping resampling.

    Args:
        frame_count: T, source frames (>= 1).
        fps_in: source frame rate (Hz).
        fps_out: target frame rate (Hz).

    Returns:
        lo (T',) int64, hi (T',) int64 source frame indices and w (T',) float64 in [0, 1]:
        new frame i = (1 - w_i) * frame lo_i + w_i * frame hi_i.
    """
    if frame_count < 1:
        raise ValueError("cannot resample a motion with zero frames")
    if not (np.isfinite(fps_in) and np.isfinite(fps_out)) or fps_in <= 0 or fps_out <= 0:
        raise ValueError(f"frame rates must be positive, got {fps_in} -> {fps_out}")
    count = max(1, int(round(frame_count * fps_out / fps_in)))
    # source position (in frames) of each new frame; computed as i * fps_in / fps_out
    pos = np.arange(count, dtype=np.float64) * (fps_in / fps_out)
    pos = np.clip(pos, 0.0, frame_count - 1)
    lo = np.floor(pos).astype(np.int64)
    # snap positions within 1e-9 of a source frame onto it, so round trips hit frames exactly
    near = np.abs(pos - np.rint(pos)) < 1e-9
    lo[near] = np.rint(pos[near]).astype(np.int64)
    lo = np.minimum(lo, frame_count - 1)
    hi = np.minimum(lo + 1, frame_count - 1)
    w = np.where(near, 0.0, pos - lo)
    return lo, hi, w


def resample(motion: Motion, fps: float) -> Motion:
    """The motion at a new frame rate with the same duration (frame_count / fps, to within a frame).

    Args:
        motion: the source clip.
        fps: target frames per second.

    Returns:
        A new Motion: joints (T', J, 3) and root_translation (T', 3) linearly interpolated (Z-up m),
        rotations (T', K, 4) slerped; name, condition, skeleton kept; ``source`` gains
        ``resampled_from_fps``. The same fps returns a copy.
    """
    fps = float(fps)
    if fps == motion.fps:
        return motion.copy()
    lo, hi, w = sample_points(motion.frame_count, motion.fps, fps)

    def lerp(a: np.ndarray) -> np.ndarray:
        wb = w.reshape((-1,) + (1,) * (a.ndim - 1))
        return ((1.0 - wb) * a[lo].astype(np.float64) + wb * a[hi].astype(np.float64)).astype(np.float32)

    rotations = root = None
    if motion.rotations is not None:
        rotations = quat.slerp(motion.rotations[lo], motion.rotations[hi], w[:, None]).astype(np.float32)
        root = lerp(motion.root_translation)
    source = dict(motion.source)
    source["resampled_from_fps"] = motion.fps
    return motion.copy(joints=lerp(motion.joints), fps=fps, rotations=rotations, root_translation=root, source=source)
