"""Per-world environment bookkeeping kernels: actions to PD targets, frame advance, reward sum, resets.

Joint layout per world (see ``morph_warp.motion.joint_coords``): ``joint_q`` has ``coords`` values
(free root 7, then H hinge angles in radians), ``joint_qd`` has ``dofs`` values (root 6, then H
hinge rates). Reference joint coordinates ``ref_q`` (F*coords) and velocities ``ref_qd`` (F*dofs)
hold one row per library frame; ``ref_qd``'s root linear part is the pelvis origin velocity.
"""

from __future__ import annotations

import numpy as np
import warp as wp

ACTION_ABSOLUTE, ACTION_RESIDUAL = 0, 1


@wp.kernel
def apply_actions_kernel(
    actions: wp.array2d[float],
    ref_q: wp.array[float],
    frame: wp.array[wp.int32],
    clip_last: wp.array[wp.int32],
    lower: wp.array[float],
    upper: wp.array[float],
    coords: int,
    hinge_start: int,
    mode: int,
    scale: float,
    # outputs
    target: wp.array[float],
):
    """PD targets of hinge h of world w. Absolute (the paper's): the action in [-1, 1] spans the
    joint range, mid + half_range * a. Residual: reference angle at the next frame + scale * a.
    Both are clamped to the joint limits."""
    w, h = wp.tid()
    a = actions[w, h]
    lo = lower[h]
    hi = upper[h]
    t = float(0.0)
    if mode == 0:
        t = 0.5 * (lo + hi) + 0.5 * (hi - lo) * a
    else:
        f = wp.min(frame[w] + 1, clip_last[w])
        t = ref_q[f * coords + hinge_start + h] + scale * a
    target[w * coords + hinge_start + h] = wp.clamp(t, lo, hi)


@wp.kernel
def velocity_targets_kernel(
    ref_qd: wp.array[float],
    frame: wp.array[wp.int32],
    clip_last: wp.array[wp.int32],
    dofs: int,
    hinge_dof_start: int,
    # outputs
    target_qd: wp.array[float],
):
    """Velocity target of hinge h of world w: the reference hinge rate (rad/s) at the next frame, held at the clip's
    last frame (the frame the position target of ``apply_actions_kernel`` reads)."""
    w, h = wp.tid()
    f = wp.min(frame[w] + 1, clip_last[w])
    target_qd[w * dofs + hinge_dof_start + h] = ref_qd[f * dofs + hinge_dof_start + h]


@wp.kernel
def advance_frame_kernel(
    clip_last: wp.array[wp.int32],
    # outputs
    frame: wp.array[wp.int32],
):
    """Next frame, held at the clip's last frame (a world that is not reset stays truncated there)."""
    w = wp.tid()
    frame[w] = wp.min(frame[w] + 1, clip_last[w])


@wp.kernel
def assign_clips_kernel(
    clips: wp.array[wp.int32],
    clip_start: wp.array[wp.int32],
    clip_length: wp.array[wp.int32],
    # outputs
    world_clip: wp.array[wp.int32],
    frame: wp.array[wp.int32],
    clip_last: wp.array[wp.int32],
):
    """World w starts clip clips[w] at its first frame."""
    w = wp.tid()
    c = clips[w]
    world_clip[w] = c
    frame[w] = clip_start[c]
    clip_last[w] = clip_start[c] + clip_length[c] - 1


@wp.kernel
def combine_reward_kernel(
    terms: wp.array2d[float],
    term_weights: wp.array[float],
    terminated: wp.array[wp.int32],
    truncated: wp.array[wp.int32],
    energy_term: int,
    energy_clip: float,
    energy_grace: int,
    # outputs
    reward: wp.array[float],
    done: wp.array[wp.int32],  # in: last step's done; out: this step's
    episode_return: wp.array[float],
    episode_length: wp.array[wp.int32],
):
    w = wp.tid()
    # a world that was done last step was reset since: its episode starts over
    ret = episode_return[w]
    length = episode_length[w]
    if done[w] != 0:
        ret = 0.0
        length = 0
    r = float(0.0)
    for k in range(terms.shape[1]):
        v = terms[w, k]
        if k == energy_term:
            # the energy term is bounded below, and ignored while the reference-state start settles
            v = wp.max(v, -energy_clip)
            if length < energy_grace:
                v = 0.0
        r += term_weights[k] * v
    reward[w] = r
    done[w] = wp.where(terminated[w] != 0 or truncated[w] != 0, 1, 0)
    episode_return[w] = ret + r
    episode_length[w] = length + 1


@wp.kernel
def reset_worlds_kernel(
    need: wp.array[wp.int32],
    frame: wp.array[wp.int32],
    ref_q: wp.array[float],
    ref_qd: wp.array[float],
    ref_lift: wp.array[float],
    root_com: wp.array[wp.vec3],
    coords: int,
    dofs: int,
    # outputs
    joint_q: wp.array[float],
    joint_qd: wp.array[float],
    target: wp.array[float],
    world_mask: wp.array[wp.bool],
    articulation_mask: wp.array[wp.bool],
):
    """Reference state initialisation of world w at its (new) frame, raised by ``ref_lift[frame]`` metres
    (root z); marks it in the reset masks.
    The free joint's linear velocity is the COM's (Newton's convention): v_origin + w x (R com)."""
    w = wp.tid()
    on = need[w] != 0
    world_mask[w] = on
    articulation_mask[w] = on
    if not on:
        return
    f = frame[w]
    for i in range(coords):
        joint_q[w * coords + i] = ref_q[f * coords + i]
        target[w * coords + i] = ref_q[f * coords + i]
    joint_q[w * coords + 2] = ref_q[f * coords + 2] + ref_lift[f]
    target[w * coords + 2] = joint_q[w * coords + 2]
    q_root = wp.quat(ref_q[f * coords + 3], ref_q[f * coords + 4], ref_q[f * coords + 5], ref_q[f * coords + 6])
    v = wp.vec3(ref_qd[f * dofs + 0], ref_qd[f * dofs + 1], ref_qd[f * dofs + 2])
    om = wp.vec3(ref_qd[f * dofs + 3], ref_qd[f * dofs + 4], ref_qd[f * dofs + 5])
    v_com = v + wp.cross(om, wp.quat_rotate(q_root, root_com[w]))
    joint_qd[w * dofs + 0] = v_com[0]
    joint_qd[w * dofs + 1] = v_com[1]
    joint_qd[w * dofs + 2] = v_com[2]
    for i in range(3, dofs):
        joint_qd[w * dofs + i] = ref_qd[f * dofs + i]


@wp.kernel
def count_overflow_kernel(
    # outputs
    overflow: wp.array[wp.int32],
    overflow_steps: wp.array[wp.int32],
):
    """Count a policy step in which MuJoCo Warp flagged any capacity overflow in world w (its ``Data.overflow``
    bits gathered over the step's solver steps, ``gather_overflow_kernel``), then clear them for the next step."""
    w = wp.tid()
    if overflow[w] != 0:
        overflow_steps[w] = overflow_steps[w] + 1
        overflow[w] = 0


@wp.kernel
def gather_overflow_kernel(
    overflow: wp.array[wp.int32],
    # outputs
    gathered: wp.array[wp.int32],
):
    """OR world w's MuJoCo Warp overflow bits of one solver step into ``gathered`` (SolverMuJoCo clears them
    before every solver step, so a policy step's several solver steps are gathered one by one)."""
    w = wp.tid()
    gathered[w] = gathered[w] | overflow[w]


@wp.kernel
def bump_seed_kernel(
    # outputs
    seed: wp.array[wp.int32],
):
    seed[0] = seed[0] + 1


# numpy references


def apply_actions_numpy(actions, ref_q, frame, clip_last, lower, upper, coords, hinge_start, mode, scale):
    n, h = actions.shape
    if mode == ACTION_ABSOLUTE:
        t = 0.5 * (lower + upper) + 0.5 * (upper - lower) * actions
    else:
        f = np.minimum(frame + 1, clip_last)
        t = ref_q.reshape(-1, coords)[f, hinge_start : hinge_start + h] + scale * actions
    return np.clip(t, lower, upper)


def velocity_targets_numpy(ref_qd, frame, clip_last, dofs, hinge_dof_start, hinges):
    """(N, hinges) velocity targets as ``velocity_targets_kernel`` writes them."""
    f = np.minimum(frame + 1, clip_last)
    return ref_qd.reshape(-1, dofs)[f, hinge_dof_start : hinge_dof_start + hinges]


def combine_reward_numpy(terms, term_weights, terminated, truncated, done_before, return_before, length_before,
                         energy_term, energy_clip, energy_grace):
    """-> (reward, done, episode_return, episode_length) as ``combine_reward_kernel`` computes them."""
    restart = done_before != 0
    ret = np.where(restart, 0.0, return_before)
    length = np.where(restart, 0, length_before)
    t = terms.astype(np.float64).copy()
    t[:, energy_term] = np.where(length < energy_grace, 0.0, np.maximum(t[:, energy_term], -energy_clip))
    reward = t @ term_weights
    done = ((terminated != 0) | (truncated != 0)).astype(np.int32)
    return reward, done, ret + reward, length + 1


def reset_state_numpy(frame, ref_q, ref_qd, root_com, coords, dofs, ref_lift=None):
    """(joint_q (N, coords), joint_qd (N, dofs)) of worlds reset at ``frame`` (root z raised by ``ref_lift[frame]``)."""
    q = ref_q.reshape(-1, coords)[frame].astype(np.float64)
    if ref_lift is not None:
        q[:, 2] += np.asarray(ref_lift, np.float64)[frame]
    qd = ref_qd.reshape(-1, dofs)[frame].astype(np.float64)
    x, y, z, w_ = q[:, 3], q[:, 4], q[:, 5], q[:, 6]
    u = np.stack([x, y, z], -1)
    c = root_com
    t = 2 * np.cross(u, c)
    r = c + w_[:, None] * t + np.cross(u, t)
    qd = qd.copy()
    qd[:, :3] = qd[:, :3] + np.cross(qd[:, 3:6], r)
    return q, qd


def gather_overflow_numpy(overflow, gathered):
    """``gathered`` after one ``gather_overflow_kernel`` launch."""
    return np.bitwise_or(np.asarray(gathered), np.asarray(overflow))


def count_overflow_numpy(overflow, overflow_steps):
    """(overflow bits after, steps after) of one ``count_overflow_kernel`` launch."""
    hit = np.asarray(overflow) != 0
    return np.zeros_like(overflow), np.asarray(overflow_steps) + hit.astype(np.asarray(overflow_steps).dtype)
