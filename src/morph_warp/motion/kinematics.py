"""Forward and inverse kinematics of the SMPL skeleton, batched over frames (numpy).

Frames: world Z-up metres. A joint's local rotation is relative to its parent's frame; in the rest
pose (all identities) every joint frame is aligned with the world axes, so a joint's global rotation
G_j = G_parent * R_j and its position p_j = p_parent + G_parent * offset_j.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from morph_warp.motion import quat
from morph_warp.motion.skeleton import Skeleton, smpl_skeleton


def forward_kinematics(
    rotations: np.ndarray, root_translation: np.ndarray, skeleton: Skeleton | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Global joint rotations and positions from local rotations.

    Args:
        rotations: (T, J, 4) local joint rotations (x, y, z, w), J = skeleton.joint_count.
        root_translation: (T, 3) world position of the root joint, Z-up metres.
        skeleton: the skeleton (default: SMPL neutral).

    Returns:
        global_rotations (T, J, 4) float64 and positions (T, J, 3) float64, world Z-up metres.
    """
    sk = skeleton or smpl_skeleton()
    rotations = np.asarray(rotations, dtype=np.float64)
    root_translation = np.asarray(root_translation, dtype=np.float64)
    if rotations.ndim != 3 or rotations.shape[1:] != (sk.joint_count, 4):
        raise ValueError(f"rotations must be (T, {sk.joint_count}, 4), got {rotations.shape}")
    if root_translation.shape != (rotations.shape[0], 3):
        raise ValueError(f"root_translation must be ({rotations.shape[0]}, 3), got {root_translation.shape}")
    g = np.empty_like(rotations)
    p = np.empty(rotations.shape[:2] + (3,))
    for j in range(sk.joint_count):
        pj = sk.parents[j]
        if pj < 0:
            g[:, j] = quat.normalize(rotations[:, j])
            p[:, j] = root_translation
        else:
            g[:, j] = quat.multiply(g[:, pj], rotations[:, j])
            p[:, j] = p[:, pj] + quat.rotate(g[:, pj], sk.offsets[j])
    return g, p


@dataclass
class IKResult:
    """Local rotations retargeted onto a skeleton from joint positions.

    Attributes:
        rotations: (T, 24, 4) float32 local rotations (x, y, z, w) on the skeleton.
        root_translation: (T, 3) float32 root (pelvis) position, Z-up metres.
        global_rotations: (T, 24, 4) float32 global joint rotations.
        residual_m: (T, J) float32 distance between the input joints and FK of the result, metres
            (non-zero where the input's bone lengths differ from the skeleton's).
    """

    rotations: np.ndarray
    root_translation: np.ndarray
    global_rotations: np.ndarray
    residual_m: np.ndarray


def _kabsch(rest: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """Rotation (T, 4) best mapping rest vectors (C, 3) onto observed vectors (T, C, 3) (unit-weighted)."""
    a = rest / np.linalg.norm(rest, axis=-1, keepdims=True)
    b = observed / np.maximum(np.linalg.norm(observed, axis=-1, keepdims=True), 1e-9)
    h = np.einsum("ci,tcj->tij", a, b)  # sum_c a_c b_c^T
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.einsum("tji,tkj->tik", vt, u)))  # det(V U^T)
    fix = np.ones(u.shape[:-1])
    fix[:, -1] = d
    r = np.einsum("tji,tj,tkj->tik", vt, fix, u)  # V diag(1,1,d) U^T
    return quat.from_matrix(r)


def inverse_kinematics(joints: np.ndarray, skeleton: Skeleton | None = None, fit_root: bool = True) -> IKResult:
    """Local rotations of ``skeleton`` that best reproduce the given joint positions.

    Each joint's global rotation aligns its rest bones to the observed bones: a shortest-arc turn from
    the parent's orientation for a joint with one child, a Kabsch fit for a joint with several
    (pelvis, spine3), and the parent's orientation for a leaf. Joints beyond J (the hands when J = 22)
    follow their parents. All joints reproduce the input exactly when its bone lengths equal the
    skeleton's. Generated data drift from them; then, with ``fit_root``, the root translation is the
    one that minimises the mean squared joint error per frame (so a pelvis placed too low by the
    generator does not push the feet into the floor); without it the root keeps the input's position.

    Args:
        joints: (T, J, 3) world joint positions, Z-up metres, SMPL order, J in {22, 24}.
        skeleton: the 24-joint target skeleton (default: SMPL neutral).
        fit_root: fit the root translation (True) or keep the input's (False).

    Returns:
        IKResult with (T, 24, 4) rotations and the (T, J) residual.
    """
    sk = skeleton or smpl_skeleton()
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[-1] != 3 or joints.shape[1] not in (22, sk.joint_count):
        raise ValueError(f"joints must be (T, 22|{sk.joint_count}, 3), got {joints.shape}")
    t_count, j_count = joints.shape[:2]
    g = np.empty((t_count, sk.joint_count, 4))
    for j in range(sk.joint_count):
        pj = sk.parents[j]
        parent_rot = quat.identity((t_count,)) if pj < 0 else g[:, pj]
        kids = [c for c in sk.children(j) if c < j_count] if j < j_count else []
        if len(kids) == 0:
            g[:, j] = parent_rot
        elif len(kids) == 1:
            c = kids[0]
            current = quat.rotate(parent_rot, np.broadcast_to(sk.offsets[c], (t_count, 3)))
            turn = quat.between(current, joints[:, c] - joints[:, j])
            g[:, j] = quat.multiply(turn, parent_rot)
        else:
            g[:, j] = _kabsch(sk.offsets[kids], joints[:, kids] - joints[:, j : j + 1])
    local = np.empty_like(g)
    for j in range(sk.joint_count):
        pj = sk.parents[j]
        local[:, j] = g[:, j] if pj < 0 else quat.multiply(quat.conjugate(g[:, pj]), g[:, j])
    local = quat.normalize(local)
    root = joints[:, 0]
    _, fk_pos = forward_kinematics(local, root, sk)
    if fit_root:
        # the translation that minimises the mean squared joint error for these rotations
        shift = np.mean(joints - fk_pos[:, :j_count], axis=1)
        root = root + shift
        fk_pos = fk_pos + shift[:, None]
    residual = np.linalg.norm(fk_pos[:, :j_count] - joints, axis=-1)
    return IKResult(
        rotations=local.astype(np.float32),
        root_translation=root.astype(np.float32),
        global_rotations=g.astype(np.float32),
        residual_m=residual.astype(np.float32),
    )


def pose_bodies(motion, ik: IKResult | None = None) -> np.ndarray:
    """World transforms of the humanoid's 24 bodies posed by a motion.

    Body origins are the motion's joint positions (exactly, for the joints it has); the hands of a
    22-joint motion are placed by FK from the wrists. Orientations come from the motion's rotations
    (FK) when present, else from inverse kinematics of its joints.

    Args:
        motion: a ``morph_warp.motion.Motion``.
        ik: ``inverse_kinematics(motion.joints)`` when the caller already has it.

    Returns:
        (T, 24, 7) float64 transforms (px, py, pz, qx, qy, qz, qw), world Z-up metres.
    """
    sk = motion.skeleton
    if motion.rotations is not None:
        g, p = forward_kinematics(motion.rotations, motion.root_translation, sk)
    else:
        ik = ik or inverse_kinematics(motion.joints, sk)
        g = ik.global_rotations.astype(np.float64)
        p = np.empty((motion.frame_count, sk.joint_count, 3))
        p[:, : motion.joint_count] = motion.joints
        for j in range(motion.joint_count, sk.joint_count):
            pj = sk.parents[j]
            p[:, j] = p[:, pj] + quat.rotate(g[:, pj], sk.offsets[j])
    p[:, : motion.joint_count] = motion.joints
    return np.concatenate([p, g], axis=-1)
