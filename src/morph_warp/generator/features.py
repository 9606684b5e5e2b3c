"""The built-in generator's motion representation: per-frame features of the 22 HumanML3D joints.

A clip of T frames (joints (T, 22, 3), world Z-up metres, floor z = 0, at ``fps``) becomes a
(T, FEATURE_DIM) float32 array, one row per frame t, in the *heading frame* of frame t (the world
rotated about +Z by -psi_t, where psi_t is the character's yaw, 0 when it faces -Y):

=========  =====  ===========================================================================
columns    unit   meaning
=========  =====  ===========================================================================
0          m      pelvis height z_t (absolute, above the floor)
1:3        m/s    pelvis horizontal velocity (p_t - p_{t-1}) * fps in the heading frame of t
3          rad/s  yaw rate wrap(psi_t - psi_{t-1}) * fps
4:67       m      joints 1..21: x, y relative to the pelvis in the heading frame of t, and the
                  absolute height z (so floating, sinking and planted feet are explicit)
=========  =====  ===========================================================================

Row 0 has no previous frame: its velocity and yaw rate repeat row 1's. Decoding integrates the
yaw rate and velocity from psi_0 = 0 and the pelvis at (0, 0): the decoded clip is the input
rotated about +Z and shifted horizontally so that it starts facing -Y over the origin (heights
are kept). The yaw comes from the hips and shoulders: left = (L_hip - R_hip) + (L_shoulder -
R_shoulder) projected on the floor, forward = left x up.
"""

from __future__ import annotations

import numpy as np

JOINTS = 22
FEATURE_DIM = 4 + 3 * (JOINTS - 1)
L_HIP, R_HIP, L_SHOULDER, R_SHOULDER = 1, 2, 16, 17


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def heading(joints: np.ndarray) -> np.ndarray:
    """(T,) yaw psi_t in radians of joints (T, J>=22, 3): 0 when the character faces -Y, positive
    counter-clockwise seen from above."""
    j = np.asarray(joints, np.float64)
    left = (j[:, L_HIP] - j[:, R_HIP]) + (j[:, L_SHOULDER] - j[:, R_SHOULDER])
    # facing -Y means left = +X; the yaw is the angle of the left axis from +X
    return np.arctan2(left[:, 1], left[:, 0])


def _rotate_z(xy: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotate (..., 2) vectors by ``angle`` (broadcast over the leading axes) about +Z."""
    c, s = np.cos(angle), np.sin(angle)
    x, y = xy[..., 0], xy[..., 1]
    return np.stack([c * x - s * y, s * x + c * y], axis=-1)


def encode(joints: np.ndarray, fps: float) -> np.ndarray:
    """Features (T, FEATURE_DIM) float32 of joints (T, J>=22, 3) Z-up metres at ``fps`` (T >= 2)."""
    j = np.asarray(joints, np.float64)[:, :JOINTS]
    if j.ndim != 3 or j.shape[0] < 2 or j.shape[2] != 3:
        raise ValueError(f"joints must be (T >= 2, 22 or 24, 3), got {np.shape(joints)}")
    psi = heading(j)
    root = j[:, 0]
    vel = np.zeros((j.shape[0], 2))
    vel[1:] = (root[1:, :2] - root[:-1, :2]) * fps
    vel[0] = vel[1]
    vel = _rotate_z(vel, -psi)
    yaw_rate = np.zeros(j.shape[0])
    yaw_rate[1:] = _wrap(psi[1:] - psi[:-1]) * fps
    yaw_rate[0] = yaw_rate[1]
    local_xy = _rotate_z(j[:, 1:, :2] - root[:, None, :2], -psi[:, None])
    local = np.concatenate([local_xy, j[:, 1:, 2:3]], axis=-1).reshape(j.shape[0], -1)
    return np.concatenate([root[:, 2:3], vel, yaw_rate[:, None], local], axis=1).astype(np.float32)


def decode(features: np.ndarray, fps: float) -> np.ndarray:
    """Joints (T, 22, 3) float32, Z-up metres, from features (T, FEATURE_DIM) (see the module docstring)."""
    f = np.asarray(features, np.float64)
    if f.ndim != 2 or f.shape[1] != FEATURE_DIM:
        raise ValueError(f"features must be (T, {FEATURE_DIM}), got {f.shape}")
    t = f.shape[0]
    psi = np.zeros(t)
    psi[1:] = np.cumsum(f[1:, 3] / fps)
    step = _rotate_z(f[:, 1:3] / fps, psi)
    step[0] = 0.0
    root_xy = np.cumsum(step, axis=0)
    local = f[:, 4:].reshape(t, JOINTS - 1, 3)
    out = np.empty((t, JOINTS, 3))
    out[:, 0, :2] = root_xy
    out[:, 0, 2] = f[:, 0]
    out[:, 1:, :2] = root_xy[:, None] + _rotate_z(local[..., :2], psi[:, None])
    out[:, 1:, 2] = local[..., 2]
    return out.astype(np.float32)


def canonical(joints: np.ndarray) -> np.ndarray:
    """Joints (T, J, 3) rotated about +Z and shifted horizontally so that frame 0 faces -Y with the
    pelvis over the origin (what :func:`decode` of :func:`encode` gives), float64."""
    j = np.asarray(joints, np.float64)
    psi0 = heading(j[:1])[0]
    xy = _rotate_z(j[..., :2] - j[0, 0, :2], -psi0)
    return np.concatenate([xy, j[..., 2:3]], axis=-1)
