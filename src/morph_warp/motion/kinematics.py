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
    roots = np.nonzero(np.asarray(sk.parents) < 0)[0]
    g[:, roots] = quat.normalize(rotations[:, roots])
    p[:, roots] = root_translation[:, None]
    # a level at a time (joints of one depth): the same products as joint by joint, in fewer, larger numpy calls
    for joints, parents in sk.depth_levels():
        gp = g[:, parents]
        g[:, joints] = quat.multiply(gp, rotations[:, joints])
        p[:, joints] = p[:, parents] + quat.rotate(gp, sk.offsets[joints])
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


# (limb root, middle joint, end, flexion axis of the middle joint in its rest frame): the limb root's twist
# about its bone is chosen so that the middle joint bends about that axis, positively (SMPL indices; the
# knees flex about +x, range [-0.1, 2.7]; the left elbow about -z, the right about +z, in joint_limits)
_LIMB_CHAINS = ((1, 4, 7, (1.0, 0.0, 0.0)), (2, 5, 8, (1.0, 0.0, 0.0)),
                (16, 18, 20, (0.0, 0.0, -1.0)), (17, 19, 21, (0.0, 0.0, 1.0)))
# the twist is kept within the limb root's range about the hinge nearest its bone (hips: z, +-1 rad;
# shoulders: x, +-1.5 rad): beyond it the hip would break its own limit to spare the knee
_TWIST_LIMIT_RAD = {1: 1.0, 2: 1.0, 16: 1.5, 17: 1.5}
# bends under this angle leave the twist as it was in the frame before (the bend plane is ill-defined)
_POLE_MIN_BEND_RAD = np.radians(15.0)


def _pole_twist(g_root: np.ndarray, bone: np.ndarray, next_bone: np.ndarray, flex_axis: np.ndarray,
                max_twist: float = np.pi) -> np.ndarray:
    """Limb-root global rotations (T, 4) twisted about their bone so that the middle joint bends about ``flex_axis``.

    Args:
        g_root: (T, 4) global rotations of the limb root (its bone already aimed at the middle joint).
        bone, next_bone: (T, 3) world vectors root -> middle and middle -> end.
        flex_axis: (3,) the middle joint's flexion axis in its rest frame (= the limb root's frame).

    The twist aligns the flexion axis, carried by ``g_root``, with the bend normal bone x next_bone.
    Frames bent less than ``_POLE_MIN_BEND_RAD`` keep the previous frame's twist (0 before the first bend);
    the twist is clipped to +-``max_twist`` radians.
    """
    u = bone / np.maximum(np.linalg.norm(bone, axis=-1, keepdims=True), 1e-9)
    v = next_bone / np.maximum(np.linalg.norm(next_bone, axis=-1, keepdims=True), 1e-9)
    n = quat.cross(u, v)
    sin_bend = np.linalg.norm(n, axis=-1)
    n_hat = n / np.maximum(sin_bend, 1e-9)[:, None]
    w = quat.rotate(g_root, np.broadcast_to(flex_axis, g_root.shape[:-1] + (3,)))
    w_perp = w - np.sum(w * u, -1, keepdims=True) * u
    phi = np.arctan2(np.sum(u * quat.cross(w_perp, n_hat), -1), np.sum(w_perp * n_hat, -1))
    bent = (np.arcsin(np.clip(sin_bend, 0.0, 1.0)) >= _POLE_MIN_BEND_RAD) & (np.sum(u * v, -1) < np.cos(_POLE_MIN_BEND_RAD))
    # the twist is relative to the untwisted aim; weakly bent frames take the last bent frame's (0 before any)
    last_bent = np.maximum.accumulate(np.where(bent, np.arange(phi.shape[0]), -1))
    twist = np.where(last_bent >= 0, np.clip(phi, -max_twist, max_twist)[np.maximum(last_bent, 0)], 0.0)
    return quat.normalize(quat.multiply(quat.from_axis_angle(u * twist[:, None]), g_root))


def inverse_kinematics(joints: np.ndarray, skeleton: Skeleton | None = None, fit_root: bool = True) -> IKResult:
    """Local rotations of ``skeleton`` that best reproduce the given joint positions.

    Each joint's global rotation aligns its rest bones to the observed bones: a shortest-arc turn from
    the parent's orientation for a joint with one child, a Kabsch fit for a joint with several
    (pelvis, spine3), and the parent's orientation for a leaf. The bone of a hip or a shoulder leaves
    its twist free; it is chosen so that the knee or elbow bends about its flexion hinge (the plane
    of hip-knee-ankle, shoulder-elbow-wrist), as a body does: a shortest-arc hip bends a knee
    sideways whenever the leg is turned out. Joints beyond J (the hands when J = 22)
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
            chain = next((ch for ch in _LIMB_CHAINS if ch[0] == j and ch[2] < j_count), None)
            if chain is not None and sk.joint_count == 24:
                _, mid, end, axis = chain
                g[:, j] = _pole_twist(g[:, j], joints[:, mid] - joints[:, j], joints[:, end] - joints[:, mid],
                                      np.asarray(axis), _TWIST_LIMIT_RAD[j])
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


def pose_bodies(motion, ik: IKResult | None = None, fk: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """World transforms of the humanoid's 24 bodies posed by a motion.

    Body origins are the motion's joint positions (exactly, for the joints it has); the hands of a
    22-joint motion are placed by FK from the wrists. Orientations come from the motion's rotations
    (FK) when present, else from inverse kinematics of its joints.

    Args:
        motion: a ``morph_warp.motion.Motion``.
        ik: ``inverse_kinematics(motion.joints)`` when the caller already has it.
        fk: ``forward_kinematics(motion.rotations, motion.root_translation, motion.skeleton)`` when the caller
            already has it (motions with rotations).

    Returns:
        (T, 24, 7) float64 transforms (px, py, pz, qx, qy, qz, qw), world Z-up metres.
    """
    sk = motion.skeleton
    if motion.rotations is not None:
        g, p = fk if fk is not None else forward_kinematics(motion.rotations, motion.root_translation, sk)
        p = p.copy()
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
