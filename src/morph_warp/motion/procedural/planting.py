"""Planting a motion on the floor: stance feet that do not slide, the body's lowest point on z = 0.

Both corrections move only the root (pelvis) translation, so the pose, the joint limits and the
bone lengths are untouched.

- :func:`lock_feet` (horizontal): between consecutive frames t and t+1 in which a foot is planted,
  the root moves by minus the foot's motion relative to the root (averaged over the planted feet),
  so a single planted foot stays exactly where it is; with no planted foot the root keeps its own
  motion.
- :func:`floor_offsets` (vertical): in frames with a planted foot the body is shifted so that its
  lowest surface point (``morph_warp.motion.surface.lowest_height`` of the humanoid's collision
  shapes) is on the floor; between such frames (flight) the shift is interpolated, and it is never
  less than what keeps the body above the floor.
"""

from __future__ import annotations

import numpy as np

from morph_warp.motion.procedural.rig import ANKLE, TOE


def foot_points(positions: np.ndarray) -> np.ndarray:
    """(T, 2, 3) a point fixed on each foot (midpoint of the ankle and toe-base joints, left then
    right) from joint positions (T, 24, 3), metres."""
    return 0.5 * (positions[:, list(ANKLE)] + positions[:, list(TOE)])


def lock_feet(root: np.ndarray, points: np.ndarray, contact: np.ndarray) -> np.ndarray:
    """Root translation corrected so that planted feet do not slide horizontally.

    Args:
        root: (T, 3) root translation, metres.
        points: (T, K, 3) a point on each foot, world metres, posed with ``root``.
        contact: (T, K) bool, foot k planted at frame t.

    Returns:
        (T, 3) float64 root translation: z unchanged, xy rebuilt from frame 0 by the rule in the
        module docstring.
    """
    root = np.asarray(root, dtype=np.float64)
    rel = np.asarray(points, dtype=np.float64)[..., :2] - root[:, None, :2]
    both = np.asarray(contact[:-1] & contact[1:], dtype=np.float64)  # (T-1, K)
    count = both.sum(axis=1)
    locked = -np.einsum("tk,tkc->tc", both, rel[1:] - rel[:-1]) / np.maximum(count, 1.0)[:, None]
    free = root[1:, :2] - root[:-1, :2]
    delta = np.where((count > 0)[:, None], locked, free)
    out = root.copy()
    out[1:, :2] = root[0, :2] + np.cumsum(delta, axis=0)
    return out


def floor_offsets(height: np.ndarray, supported: np.ndarray) -> np.ndarray:
    """Vertical shift per frame that puts the body on the floor (module docstring).

    Args:
        height: (T,) lowest body point above the floor, metres.
        supported: (T,) bool, a foot is planted.

    Returns:
        (T,) float64 shift to add to the root's z, metres.
    """
    h = np.asarray(height, dtype=np.float64)
    idx = np.nonzero(supported)[0]
    if idx.size == 0:
        shift = np.full_like(h, -h.min())
    else:
        shift = np.interp(np.arange(h.shape[0]), idx, -h[idx])
    return np.maximum(shift, -h)


def detect_contacts(points: np.ndarray, fps: float, height_m: float = 0.03, speed_mps: float = 0.3) -> np.ndarray:
    """(T, K) bool: a foot point is planted where it is below ``height_m`` and moves slower than
    ``speed_mps`` horizontally (for motions that carry no contact labels, e.g. after splicing).

    Args:
        points: (T, K, 3) foot points (e.g. :func:`foot_points`), world metres; heights are taken
            relative to the lowest one of the clip.
        fps: frames per second.
    """
    p = np.asarray(points, dtype=np.float64)
    z = p[..., 2] - p[..., 2].min()
    v = np.zeros(p.shape[:2])
    step = np.linalg.norm(np.diff(p[..., :2], axis=0), axis=-1) * fps
    v[1:] = step
    v[:-1] = np.maximum(v[:-1], step) if p.shape[0] > 1 else v[:-1]
    return (z < height_m) & (v < speed_mps)
