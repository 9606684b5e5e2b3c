"""Arm poses from wrist targets: two-bone IK from the shoulder to the wrist in the chest frame.

Targets are given in the **spine3 (chest) frame** and **left-semantic**: x away from the body's
midline on the arm's own side, y backwards, z up (the right arm's targets are mirrored, x -> -x).
So a gesture written once works for either arm and moves with the torso. The elbow bends about its
z axis; where it points is set by an "elbow direction" (also left-semantic, chest frame), e.g.
down-and-out for a raised hand.
"""

from __future__ import annotations

import numpy as np

from morph_warp.motion import quat
from morph_warp.motion.procedural.curves import tween
from morph_warp.motion.procedural.ik import chain_lengths, two_bone_ik
from morph_warp.motion.procedural.rig import (
    COLLAR,
    ELBOW,
    LIMITS,
    NEUTRAL,
    SHOULDER,
    SIDE_SIGN,
    WRIST,
    angles_to_rotations,
    rig,
    rotations_to_angles,
)

_Z = np.array([0.0, 0.0, 1.0])
_MIRROR = np.array([-1.0, 1.0, 1.0])


def arm_angles(
    side: int, wrist: np.ndarray, elbow_dir: np.ndarray, collar: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Shoulder and elbow angles that put one wrist at its targets.

    Args:
        side: 0 left arm, 1 right arm.
        wrist: (N, 3) wrist targets, chest frame, left-semantic, metres.
        elbow_dir: (N, 3) where the elbow should point (any length), chest frame, left-semantic.
        collar: (N, 3) left-semantic collar angles (default: neutral).

    Returns:
        shoulder (N, 3) and elbow (N, 3) left-semantic per-axis angles, radians, within the limits.
    """
    r = rig()
    c, s, e, w = COLLAR[side], SHOULDER[side], ELBOW[side], WRIST[side]
    n = wrist.shape[0]
    mirror = _MIRROR if side == 1 else np.ones(3)
    target = np.asarray(wrist, dtype=np.float64) * mirror
    pole = np.asarray(elbow_dir, dtype=np.float64) * mirror
    collar_sem = np.broadcast_to(NEUTRAL[c], (n, 3)) if collar is None else collar
    r_collar = angles_to_rotations((collar_sem * SIDE_SIGN[c])[:, None], [c])[:, 0]
    base = r.offsets[c] + quat.rotate(r_collar, r.offsets[s])
    line = target - base
    line = line / np.maximum(np.linalg.norm(line, axis=-1, keepdims=True), 1e-9)
    hinge_world = (1.0 if side == 0 else -1.0) * np.cross(line, pole)
    flex = -1.0 if side == 0 else 1.0
    _, longest, _ = chain_lengths(r.offsets[e], r.offsets[w], _Z)
    g_shoulder, theta = two_bone_ik(base, target, r.offsets[e], r.offsets[w], _Z, flex, hinge_world,
                                    0.995 * longest, tuple(LIMITS[e, 2]))
    local = quat.multiply(quat.conjugate(r_collar), g_shoulder)
    sh = rotations_to_angles(local[:, None], [s])[:, 0]
    sh = np.clip(sh, LIMITS[s, :, 0], LIMITS[s, :, 1])
    el = np.zeros((n, 3))
    el[:, 2] = theta
    return sh * SIDE_SIGN[s], el * SIDE_SIGN[e]


def arm_keys(t: np.ndarray, side: int, key_times, wrists, elbow_dirs) -> tuple[np.ndarray, np.ndarray]:
    """Arm angles (shoulder, elbow; (N, 3) each, left-semantic) along keyframed wrist targets.

    The wrist and the elbow direction are tweened between keys (smoothstep, zero velocity at each
    key); ``key_times`` in seconds, ``wrists`` and ``elbow_dirs`` (K, 3) left-semantic chest frame.
    """
    wrist = tween(t, key_times, wrists)
    pole = tween(t, key_times, elbow_dirs)
    return arm_angles(side, wrist, pole)


def apply_arm(angles: np.ndarray, side: int, shoulder: np.ndarray, elbow: np.ndarray, weight: np.ndarray) -> None:
    """Blend an arm pose into ``angles`` (N, 24, 3) left-semantic, in place: weight (N,) in [0, 1]."""
    w = np.asarray(weight)[:, None]
    s, e = SHOULDER[side], ELBOW[side]
    angles[:, s] = angles[:, s] * (1.0 - w) + shoulder * w
    angles[:, e] = angles[:, e] * (1.0 - w) + elbow * w


def neutral_wrist(side: int) -> np.ndarray:
    """(3,) the neutral pose's wrist, chest frame, left-semantic."""
    p = rig().neutral_wrist[side]
    return p * _MIRROR if side == 1 else p.copy()


def neutral_elbow_dir(side: int) -> np.ndarray:
    """(3,) where the neutral pose's elbow points, chest frame, left-semantic."""
    d = rig().neutral_elbow_dir[side]
    return d * _MIRROR if side == 1 else d.copy()


def shoulder_point(side: int) -> np.ndarray:
    """(3,) the shoulder joint at rest, chest frame, left-semantic."""
    p = rig().shoulder[side]
    return p * _MIRROR if side == 1 else p.copy()
