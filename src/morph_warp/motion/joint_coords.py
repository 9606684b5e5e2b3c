"""Conversion between local joint rotations and the humanoid's Newton joint coordinates (numpy only).

Layout of one world's ``joint_q`` (76 floats): the free root joint's 7 coordinates
``(px, py, pz, qx, qy, qz, qw)`` — the pelvis body's world position (metres, Z-up) and world
orientation — then 3 hinge angles (radians) for each of bodies 1..23 in SMPL joint order, in that
body's hinge order ``hinge_axes[j]`` (see :data:`morph_warp.motion.joint_limits.HINGE_ORDER`).
``joint_qd`` (75 floats) is the free joint's 6 velocities — the linear velocity of the pelvis's centre
of mass and its angular velocity, both in the world frame (Newton's convention); the pelvis's only
shape is a sphere centred on its joint, so that centre of mass is the pelvis origin — followed by the
69 hinge rates (rad/s).

Hinges of one body compose intrinsically, each about its axis in the frame rotated by the ones
before it: with hinge order (i, j, k) and angles (a, b, c) the body's rotation relative to its parent
is R = R_i(a) R_j(b) R_k(c). This is Newton's ``compute_3d_rotational_dofs`` (``rot = q_2 q_1 q_0``
with each axis carried through the rotations before it, which equals ``R_0 R_1 R_2``) and MuJoCo's
chain of hinges on one body. The decomposition returns a in (-pi, pi], b in [-pi/2, pi/2], c in (-pi, pi];
where |b| = pi/2 (gimbal lock) only a + c or a - c is defined and c is set to 0.
"""

from __future__ import annotations

import numpy as np

from morph_warp.motion import quat

JOINT_COUNT = 24
HINGE_JOINT_COUNT = JOINT_COUNT - 1
ROOT_COORD_COUNT = 7
ROOT_DOF_COUNT = 6
JOINT_COORD_COUNT = ROOT_COORD_COUNT + 3 * HINGE_JOINT_COUNT  # 76
JOINT_DOF_COUNT = ROOT_DOF_COUNT + 3 * HINGE_JOINT_COUNT  # 75

_GIMBAL_EPS = 1e-9


def default_hinge_axes() -> np.ndarray:
    """(24, 3) int64 hinge axis order of every body of the bundled humanoid (row 0, the root, is -1)."""
    from morph_warp.motion.skeleton import smpl_skeleton
    from morph_warp.motion.joint_limits import HINGE_ORDER

    names = smpl_skeleton().names
    axes = np.full((JOINT_COUNT, 3), -1, dtype=np.int64)
    for j in range(1, JOINT_COUNT):
        axes[j] = HINGE_ORDER[names[j]]
    return axes


def _check_axes(hinge_axes) -> np.ndarray:
    axes = default_hinge_axes() if hinge_axes is None else np.asarray(hinge_axes, dtype=np.int64)
    if axes.shape != (JOINT_COUNT, 3):
        raise ValueError(f"hinge_axes must be ({JOINT_COUNT}, 3), got {axes.shape}")
    for j in range(1, JOINT_COUNT):
        if sorted(axes[j].tolist()) != [0, 1, 2]:
            raise ValueError(f"hinge_axes[{j}] = {axes[j].tolist()} is not a permutation of (0, 1, 2)")
    return axes


def _parity(order) -> float:
    """+1 for a cyclic axis order (xyz, yzx, zxy), -1 otherwise: e_i x e_j = parity * e_k."""
    i, j, _ = order
    return 1.0 if (j - i) % 3 == 1 else -1.0


def euler_to_quat(angles: np.ndarray, order) -> np.ndarray:
    """Intrinsic Euler angles (..., 3) radians about axes ``order`` (i, j, k) -> quaternions (..., 4).

    The result is R_i(angles[..., 0]) R_j(angles[..., 1]) R_k(angles[..., 2]), (x, y, z, w).
    """
    angles = np.asarray(angles, dtype=np.float64)
    out = None
    for n, axis in enumerate(order):
        aa = np.zeros(angles.shape[:-1] + (3,))
        aa[..., axis] = angles[..., n]
        q = quat.from_axis_angle(aa)
        out = q if out is None else quat.multiply(out, q)
    return out


def quat_to_euler(q: np.ndarray, order) -> np.ndarray:
    """Quaternions (..., 4) (x, y, z, w) -> intrinsic Euler angles (..., 3) about axes ``order``.

    Inverse of :func:`euler_to_quat` (up to the quaternion's sign); ranges and the gimbal-lock
    convention are in the module docstring.
    """
    i, j, k = order
    s = _parity(order)
    m = quat.to_matrix(quat.normalize(q))
    cos_b = np.sqrt(m[..., i, i] ** 2 + m[..., i, j] ** 2)
    b = np.arctan2(s * m[..., i, k], cos_b)
    regular = cos_b > _GIMBAL_EPS
    a = np.where(regular, np.arctan2(-s * m[..., j, k], m[..., k, k]), np.arctan2(s * m[..., k, j], m[..., j, j]))
    c = np.where(regular, np.arctan2(-s * m[..., i, j], m[..., i, i]), 0.0)
    return np.stack([a, b, c], axis=-1)


def wrap_angle(x: np.ndarray) -> np.ndarray:
    """Angles (radians) wrapped into [-pi, pi)."""
    return (np.asarray(x, dtype=np.float64) + np.pi) % (2.0 * np.pi) - np.pi


def default_hinge_limits() -> np.ndarray:
    """(23, 3, 2) float64 lower/upper limits (radians) of the bundled humanoid's hinges, bodies 1..23 in
    SMPL order, each body's hinges in its hinge order (the layout of ``joint_q[7:]``)."""
    from morph_warp.motion.joint_limits import joint_ranges
    from morph_warp.motion.skeleton import smpl_skeleton

    names, axes = smpl_skeleton().names, default_hinge_axes()
    return np.stack([joint_ranges(names[j])[axes[j]] for j in range(1, JOINT_COUNT)])


def select_hinge_branch(angles: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """Of the two Euler triples of each rotation, the one that best respects the hinge limits.

    A rotation R_i(a) R_j(b) R_k(c) (distinct axes) is also R_i(a + pi) R_j(pi - b) R_k(c + pi).
    :func:`quat_to_euler` returns the branch with |b| <= pi/2, so a knee bent past 90 degrees about
    its middle axis comes out as the other triple, about pi outside the limits of the first and
    last hinge. Here each triple is replaced by the other one (wrapped into [-pi, pi)) where that
    has the smaller summed squared excess over ``limits``.

    Args:
        angles: (..., J, 3) Euler triples from :func:`quat_to_euler`, radians.
        limits: (J, 3, 2) lower/upper limit of every hinge, radians.

    Returns:
        (..., J, 3) float64 triples describing the same rotations.
    """
    angles = np.asarray(angles, dtype=np.float64)
    lower, upper = np.asarray(limits, dtype=np.float64)[..., 0], np.asarray(limits, dtype=np.float64)[..., 1]
    other = wrap_angle(np.stack([angles[..., 0] + np.pi, np.pi - angles[..., 1], angles[..., 2] + np.pi], -1))

    def excess(x):
        return (np.clip(lower - x, 0.0, None) ** 2 + np.clip(x - upper, 0.0, None) ** 2).sum(-1)

    use_other = excess(other) < excess(angles)
    return np.where(use_other[..., None], other, angles)


def local_rotations_to_joint_q(
    rotations: np.ndarray, root_translation: np.ndarray, hinge_axes: np.ndarray | None = None,
    hinge_limits: np.ndarray | None = None,
) -> np.ndarray:
    """Newton joint coordinates of the humanoid from local joint rotations.

    Args:
        rotations: (T, 24, 4) local joint rotations (x, y, z, w) in SMPL order; row 0 is the
            pelvis's world orientation.
        root_translation: (T, 3) world position of the pelvis joint, Z-up metres.
        hinge_axes: (24, 3) hinge order per body (default: the bundled humanoid's).
        hinge_limits: optional (23, 3, 2) hinge limits (radians, hinge order; ``default_hinge_limits``):
            each body's angles are then the Euler branch closer to them (:func:`select_hinge_branch`).

    Returns:
        (T, 76) float64 joint_q (layout in the module docstring; hinge angles in radians).
    """
    axes = _check_axes(hinge_axes)
    rotations = np.asarray(rotations, dtype=np.float64)
    root_translation = np.asarray(root_translation, dtype=np.float64)
    if rotations.ndim != 3 or rotations.shape[1:] != (JOINT_COUNT, 4):
        raise ValueError(f"rotations must be (T, {JOINT_COUNT}, 4), got {rotations.shape}")
    t = rotations.shape[0]
    if root_translation.shape != (t, 3):
        raise ValueError(f"root_translation must be ({t}, 3), got {root_translation.shape}")
    q = np.empty((t, JOINT_COORD_COUNT))
    q[:, :3] = root_translation
    q[:, 3:7] = quat.normalize(rotations[:, 0])
    hinges = np.empty((t, HINGE_JOINT_COUNT, 3))
    for order in {tuple(a) for a in axes[1:].tolist()}:
        sel = np.array([tuple(axes[j]) == order for j in range(1, JOINT_COUNT)])
        hinges[:, sel] = quat_to_euler(rotations[:, 1:][:, sel], order)
    if hinge_limits is not None:
        hinges = select_hinge_branch(hinges, hinge_limits)
    q[:, ROOT_COORD_COUNT:] = hinges.reshape(t, -1)
    return q


def joint_q_to_local_rotations(
    joint_q: np.ndarray, hinge_axes: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Local joint rotations of the humanoid from Newton joint coordinates.

    Args:
        joint_q: (T, 76) joint coordinates (layout in the module docstring).
        hinge_axes: (24, 3) hinge order per body (default: the bundled humanoid's).

    Returns:
        rotations (T, 24, 4) float64 local rotations (x, y, z, w), row 0 the pelvis's world
        orientation; root_translation (T, 3) float64 pelvis world position, Z-up metres.
    """
    axes = _check_axes(hinge_axes)
    joint_q = np.asarray(joint_q, dtype=np.float64)
    if joint_q.ndim != 2 or joint_q.shape[1] != JOINT_COORD_COUNT:
        raise ValueError(f"joint_q must be (T, {JOINT_COORD_COUNT}), got {joint_q.shape}")
    t = joint_q.shape[0]
    rotations = np.empty((t, JOINT_COUNT, 4))
    rotations[:, 0] = quat.normalize(joint_q[:, 3:7])
    hinges = joint_q[:, ROOT_COORD_COUNT:].reshape(t, HINGE_JOINT_COUNT, 3)
    for j in range(1, JOINT_COUNT):
        rotations[:, j] = euler_to_quat(hinges[:, j - 1], tuple(axes[j]))
    return rotations, joint_q[:, :3].copy()
