"""Analytic two-bone inverse kinematics (legs, arms), batched over frames (numpy).

A chain: a first joint (hip, shoulder) at ``base``, a middle hinge (knee, elbow) whose rest offset
from the first joint is ``upper``, and an end joint (ankle, wrist) at rest offset ``lower`` from the
middle one; the middle joint bends about the unit local axis ``hinge`` (x for the knee, z for the
elbow). For a target end position the middle angle ``theta`` follows from the distance alone:

    |upper + R_hinge(theta) lower|^2 = |upper|^2 + |lower|^2 + 2 (k0 + k1 cos(theta) + k2 sin(theta))

with ``k0 = (upper.h)(lower.h)``, ``k1 = upper.lower - k0``, ``k2 = upper.(h x lower)``. The first
joint's global rotation then maps the bent chain's end direction onto the target direction and the
hinge axis onto the requested world axis (made perpendicular to the target direction), which fixes
the swivel of the chain (where the knee or elbow points).
"""

from __future__ import annotations

import numpy as np

from morph_warp.motion import quat


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def frame_rotation(local_a: np.ndarray, local_b: np.ndarray, world_a: np.ndarray, world_b: np.ndarray) -> np.ndarray:
    """Rotations (T, 4) taking direction ``local_a`` exactly onto ``world_a`` and ``local_b`` as
    close as possible onto ``world_b`` (all (T, 3) or broadcastable; b need not be perpendicular)."""
    e1 = _unit(np.broadcast_to(local_a, np.broadcast_shapes(np.shape(local_a), np.shape(world_a))))
    e2 = _unit(local_b - np.sum(local_b * e1, -1, keepdims=True) * e1)
    e3 = np.cross(e1, e2)
    f1 = _unit(world_a)
    f2 = world_b - np.sum(world_b * f1, -1, keepdims=True) * f1
    # a world_b parallel to world_a leaves the swivel free: fall back on any perpendicular
    weak = np.linalg.norm(f2, axis=-1, keepdims=True) < 1e-6
    if np.any(weak):
        alt = np.where(np.abs(f1[..., :1]) < 0.9, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
        alt = alt - np.sum(alt * f1, -1, keepdims=True) * f1
        f2 = np.where(weak, alt, f2)
    f2 = _unit(f2)
    f3 = np.cross(f1, f2)
    e = np.stack([e1, e2, e3], axis=-1)  # columns
    f = np.stack([f1, f2, f3], axis=-1)
    return quat.from_matrix(f @ np.swapaxes(e, -1, -2))


def hinge_rotate(axis: np.ndarray, theta: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Vector ``v`` (3,) rotated about the unit ``axis`` (3,) by angles ``theta`` (T,) -> (T, 3)."""
    c = np.cos(theta)[:, None]
    s = np.sin(theta)[:, None]
    return v * c + np.cross(axis, v) * s + axis * (axis @ v) * (1.0 - c)


def chain_lengths(upper: np.ndarray, lower: np.ndarray, hinge: np.ndarray) -> tuple[float, float, float]:
    """(shortest, longest chain length, angle of the longest) over all hinge angles, metres / radians."""
    k0 = (upper @ hinge) * (lower @ hinge)
    k1 = upper @ lower - k0
    k2 = upper @ np.cross(hinge, lower)
    big = np.hypot(k1, k2)
    base = upper @ upper + lower @ lower + 2.0 * k0
    return float(np.sqrt(max(base - 2.0 * big, 0.0))), float(np.sqrt(base + 2.0 * big)), float(np.arctan2(k2, k1))


def two_bone_ik(
    base: np.ndarray,
    target: np.ndarray,
    upper: np.ndarray,
    lower: np.ndarray,
    hinge: np.ndarray,
    flex_sign: float,
    hinge_world: np.ndarray,
    reach: float,
    theta_range: tuple[float, float],
) -> tuple[np.ndarray, np.ndarray]:
    """Solve a two-bone chain for its end to reach ``target``.

    Args:
        base: (T, 3) position of the first joint, metres (any frame, the same as ``target``'s).
        target: (T, 3) wanted end-joint position, metres.
        upper: (3,) rest offset of the middle joint from the first joint (first joint's frame).
        lower: (3,) rest offset of the end joint from the middle joint (middle joint's frame).
        hinge: (3,) unit bending axis of the middle joint, its local frame.
        flex_sign: +1 when flexion is a positive rotation about ``hinge`` (knee about x), -1 when
            negative (left elbow about z).
        hinge_world: (T, 3) where the hinge axis should point (same frame as ``target``); its part
            perpendicular to the target direction is used.
        reach: the longest chain length to use, metres (targets farther away are not reached: the
            end stops on the line towards them).
        theta_range: (lo, hi) limits of the middle angle, radians.

    Returns:
        rotation (T, 4): the first joint's rotation (x, y, z, w) in the frame of ``base``;
        theta (T,): the middle joint's angle about ``hinge``, radians.
    """
    upper = np.asarray(upper, dtype=np.float64)
    lower = np.asarray(lower, dtype=np.float64)
    hinge = _unit(np.asarray(hinge, dtype=np.float64))
    d_vec = np.asarray(target, dtype=np.float64) - np.asarray(base, dtype=np.float64)
    shortest, longest, phi = chain_lengths(upper, lower, hinge)
    d = np.clip(np.linalg.norm(d_vec, axis=-1), 1.02 * shortest, min(reach, longest))
    k0 = (upper @ hinge) * (lower @ hinge)
    k1 = upper @ lower - k0
    k2 = upper @ np.cross(hinge, lower)
    big = np.hypot(k1, k2)
    c = ((d * d - upper @ upper - lower @ lower) / 2.0 - k0) / max(big, 1e-12)
    theta = phi + flex_sign * np.arccos(np.clip(c, -1.0, 1.0))
    theta = np.clip(theta, theta_range[0], theta_range[1])
    end_local = upper + hinge_rotate(hinge, theta, lower)  # (T, 3) chain end in the first joint's frame
    rotation = frame_rotation(end_local, np.broadcast_to(hinge, end_local.shape), d_vec, hinge_world)
    return rotation, theta
