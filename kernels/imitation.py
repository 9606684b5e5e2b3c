"""Fused per-world imitation kernels: observation, and reward + termination.

Layout (N worlds, B bodies per world, F reference frames in the whole motion library):
- body_q (N*B,) wp.transform, world Z-up metres; body_qd (N*B,) wp.spatial_vector with Newton's
  convention (linear velocity of the body's centre of mass, angular velocity), world frame, m/s, rad/s;
  body_com (N*B,) wp.vec3 centre of mass in the body frame, metres.
- reference library: ref_pos, ref_vel, ref_angvel (F*B,) wp.vec3 and ref_rot (F*B,) wp.quat: body
  origin positions (m), origin linear velocities (m/s), angular velocities (rad/s), orientations,
  all world frame; ``frame`` (N,) int32 the library frame each world's simulation is at.

The heading frame of a world is the yaw of its simulated root (body 0): the rotation about +Z that
takes the root's local +X axis, projected on the floor, onto world +X. Observations are expressed
in it, relative to the simulated root position.

Observation of one world, D = B*39 + 1 float32 values, in this order (each block B bodies x width):
  [0]            root height above the floor (m)
  ref_rot        B x 6  reference orientation l+1 (first two columns of its matrix, heading frame)
  ref_pos        B x 3  reference position l+1 minus simulated root position (heading frame, m)
  d_rot          B x 6  rotation from simulated to reference orientation, q_ref * q_sim^-1 (6-D, heading frame)
  d_pos          B x 3  reference position l+1 minus simulated position (heading frame, m)
  d_vel          B x 3  reference velocity l+1 minus simulated origin velocity (heading frame, m/s)
  d_angvel       B x 3  reference angular velocity l+1 minus simulated angular velocity (heading frame, rad/s)
  sim_rot        B x 6  simulated orientation (heading frame)
  sim_pos        B x 3  simulated position minus root position (heading frame, m)
  sim_vel        B x 3  simulated origin velocity (heading frame, m/s)
  sim_angvel     B x 3  simulated angular velocity (heading frame, rad/s)
The first six blocks are the paper's state s_l; the last four (the simulated body state, as in PHC)
let the policy see its own pose directly.

Reward terms of one world after a step (unscaled; weights live in the config), the first five columns of (N, K):
  0 rot     exp(-k_rot * mean_b angle(q_ref, q_sim)^2)           (angle in radians)
  1 pos     exp(-k_pos * mean_b,xyz (p_ref - p_sim)^2)           (metres)
  2 vel     exp(-k_vel * mean_b,xyz (v_ref - v_sim)^2)           (m/s)
  3 angvel  exp(-k_angvel * mean_b,xyz (w_ref - w_sim)^2)        (rad/s)
  4 energy  -sum_dof |tau * qdot| (W), tau = ke (q_target - q) + kd (qdot_target - qdot) of each hinge DoF
This is the squared-error form of the Morph code and PHC; DESIGN.md's k defaults are
k_pos 100, k_rot 10, k_vel 0.1, k_angvel 0.1. Columns after the fifth belong to other kernels
(``contact_slip``), launched before this one: a world with a non-finite or exploded state gets 0 in every column.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from morph_warp.motion import quat

OBS_PER_BODY = 39
REWARD_TERMS = ("rot", "pos", "vel", "angvel", "energy")
OBSERVATION_VERSIONS = (1, 2)
"""2: the layout above. 1: the same, but d_angvel took the reference angular velocity of frame l instead of l+1 (a
mistake, fixed 2026-12-17); policies trained with it keep it (``sim.env.EnvConfig.observation_version``)"""
OBSERVATION_VERSION = 2


def _angvel_ahead(version: int) -> int:
    if version not in OBSERVATION_VERSIONS:
        raise ValueError(f"observation version must be one of {OBSERVATION_VERSIONS}, got {version}")
    return 1 if version >= 2 else 0


def observation_size(body_count: int) -> int:
    return body_count * OBS_PER_BODY + 1


@wp.func
def heading_inverse(q_root: wp.quat) -> wp.quat:
    """Rotation about +Z that undoes the root's yaw."""
    x = wp.quat_rotate(q_root, wp.vec3(1.0, 0.0, 0.0))
    yaw = wp.atan2(x[1], x[0])
    return wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), -yaw)


@wp.func
def writerot6_numpy(obs: wp.array2d[float], w: int, col: int, q: wp.quat):
    c0 = wp.quat_rotate(q, wp.vec3(1.0, 0.0, 0.0))
    c1 = wp.quat_rotate(q, wp.vec3(0.0, 1.0, 0.0))
    obs[w, col + 0] = c0[0]
    obs[w, col + 1] = c0[1]
    obs[w, col + 2] = c0[2]
    obs[w, col + 3] = c1[0]
    obs[w, col + 4] = c1[1]
    obs[w, col + 5] = c1[2]


@wp.func
def write_vec3(obs: wp.array2d[float], w: int, col: int, v: wp.vec3):
    obs[w, col + 0] = v[0]
    obs[w, col + 1] = v[1]
    obs[w, col + 2] = v[2]


@wp.func
def origin_velocity(qd: wp.spatial_vector, X: wp.transform, com: wp.vec3) -> wp.vec3:
    """Linear velocity of the body origin from Newton's COM-referenced twist."""
    w = wp.spatial_bottom(qd)
    r = wp.quat_rotate(wp.transform_get_rotation(X), com)
    return wp.spatial_top(qd) - wp.cross(w, r)


@wp.func
def body_state(body_q: wp.array[wp.transform], body_qd: wp.array[wp.spatial_vector], body_com: wp.array[wp.vec3], i: int):
    """Position, orientation, origin linear velocity and angular velocity of body i (world frame)."""
    X = body_q[i]
    qd = body_qd[i]
    return (wp.transform_get_translation(X), wp.transform_get_rotation(X), origin_velocity(qd, X, body_com[i]),
            wp.spatial_bottom(qd))


@wp.kernel
def imitation_observation_kernel(
    body_q: wp.array[wp.transform],
    body_qd: wp.array[wp.spatial_vector],
    body_com: wp.array[wp.vec3],
    ref_pos: wp.array[wp.vec3],
    ref_rot: wp.array[wp.quat],
    ref_vel: wp.array[wp.vec3],
    ref_angvel: wp.array[wp.vec3],
    frame: wp.array[wp.int32],
    clip_last: wp.array[wp.int32],
    body_count: int,
    angvel_ahead: int,
    # outputs
    obs: wp.array2d[float],
):
    w = wp.tid()
    B = body_count
    root = body_q[w * B]
    root_p = wp.transform_get_translation(root)
    hinv = heading_inverse(wp.transform_get_rotation(root))
    f = frame[w]
    f_next = wp.min(f + 1, clip_last[w])
    obs[w, 0] = root_p[2]
    for b in range(B):
        p, q, v, om = body_state(body_q, body_qd, body_com, w * B + b)
        rp = ref_pos[f_next * B + b]
        rq = ref_rot[f_next * B + b]
        rv = ref_vel[f_next * B + b]
        rw = ref_angvel[wp.min(f + angvel_ahead, clip_last[w]) * B + b]
        writerot6_numpy(obs, w, 1 + b * 6, hinv * rq)
        write_vec3(obs, w, 1 + B * 6 + b * 3, wp.quat_rotate(hinv, rp - root_p))
        writerot6_numpy(obs, w, 1 + B * 9 + b * 6, hinv * (rq * wp.quat_inverse(q)) * wp.quat_inverse(hinv))
        write_vec3(obs, w, 1 + B * 15 + b * 3, wp.quat_rotate(hinv, rp - p))
        write_vec3(obs, w, 1 + B * 18 + b * 3, wp.quat_rotate(hinv, rv - v))
        write_vec3(obs, w, 1 + B * 21 + b * 3, wp.quat_rotate(hinv, rw - om))
        writerot6_numpy(obs, w, 1 + B * 24 + b * 6, hinv * q)
        write_vec3(obs, w, 1 + B * 30 + b * 3, wp.quat_rotate(hinv, p - root_p))
        write_vec3(obs, w, 1 + B * 33 + b * 3, wp.quat_rotate(hinv, v))
        write_vec3(obs, w, 1 + B * 36 + b * 3, wp.quat_rotate(hinv, om))


@wp.kernel
def imitation_reward_kernel(
    body_q: wp.array[wp.transform],
    body_qd: wp.array[wp.spatial_vector],
    body_com: wp.array[wp.vec3],
    joint_q: wp.array[float],
    joint_qd: wp.array[float],
    joint_target: wp.array[float],
    joint_target_qd: wp.array[float],
    dof_ke: wp.array[float],
    dof_kd: wp.array[float],
    ref_pos: wp.array[wp.vec3],
    ref_rot: wp.array[wp.quat],
    ref_vel: wp.array[wp.vec3],
    ref_angvel: wp.array[wp.vec3],
    frame: wp.array[wp.int32],
    clip_last: wp.array[wp.int32],
    body_count: int,
    coords_per_world: int,
    dofs_per_world: int,
    hinge_coord_start: int,
    hinge_dof_start: int,
    k_rot: float,
    k_pos: float,
    k_vel: float,
    k_angvel: float,
    max_mpjpe: float,
    max_speed: float,
    max_angvel: float,
    max_body_error: float,
    max_root_drift: float,
    # outputs
    terms: wp.array2d[float],
    mpjpe: wp.array[float],
    terminated: wp.array[wp.int32],
    truncated: wp.array[wp.int32],
):
    w = wp.tid()
    B = body_count
    f = frame[w]
    e_rot = float(0.0)
    e_pos = float(0.0)
    e_vel = float(0.0)
    e_ang = float(0.0)
    err = float(0.0)
    err_max = float(0.0)
    err_pose = float(0.0)
    finite = int(1)
    dp0 = ref_pos[f * B] - wp.transform_get_translation(body_q[w * B])  # the root's position error
    for b in range(B):
        p, q, v, om = body_state(body_q, body_qd, body_com, w * B + b)
        dp = ref_pos[f * B + b] - p
        dq = ref_rot[f * B + b] * wp.quat_inverse(q)
        ang = 2.0 * wp.acos(wp.min(wp.abs(dq[3]) / wp.max(wp.length(dq), 1.0e-9), 1.0))
        dv = ref_vel[f * B + b] - v
        dw = ref_angvel[f * B + b] - om
        e_rot += ang * ang
        e_pos += wp.dot(dp, dp)
        e_vel += wp.dot(dv, dv)
        e_ang += wp.dot(dw, dw)
        body_err = wp.length(dp)
        err += body_err
        err_pose += wp.length(dp - dp0)
        err_max = wp.max(err_max, body_err)
        if not (wp.isfinite(p) and wp.isfinite(v) and wp.isfinite(om)):
            finite = 0
        elif wp.length(v) > max_speed or wp.length(om) > max_angvel:
            finite = 0  # exploded: finite but not a body's motion; treated like a non-finite state
    fb = float(B)
    power = float(0.0)
    for d in range(dofs_per_world - hinge_dof_start):
        qi = joint_q[w * coords_per_world + hinge_coord_start + d]
        qdi = joint_qd[w * dofs_per_world + hinge_dof_start + d]
        tau = dof_ke[w * dofs_per_world + hinge_dof_start + d] * (
            joint_target[w * coords_per_world + hinge_coord_start + d] - qi
        ) + dof_kd[w * dofs_per_world + hinge_dof_start + d] * (joint_target_qd[w * dofs_per_world + hinge_dof_start + d] - qdi)
        power += wp.abs(tau * qdi)
    m = err / fb
    if finite == 0 or not wp.isfinite(power):
        for k in range(terms.shape[1]):
            terms[w, k] = 0.0  # the columns other kernels wrote before this one too
        mpjpe[w] = max_mpjpe * 2.0
        terminated[w] = 1
    else:
        terms[w, 0] = wp.exp(-k_rot * e_rot / fb)
        terms[w, 1] = wp.exp(-k_pos * e_pos / (3.0 * fb))
        terms[w, 2] = wp.exp(-k_vel * e_vel / (3.0 * fb))
        terms[w, 3] = wp.exp(-k_angvel * e_ang / (3.0 * fb))
        terms[w, 4] = -power
        mpjpe[w] = m
        if max_root_drift > 0.0:  # the pose about the root, and the root's drift, judged apart
            terminated[w] = wp.where(err_pose / fb > max_mpjpe or wp.length(dp0) > max_root_drift or err_max > max_body_error, 1, 0)
        else:
            terminated[w] = wp.where(m > max_mpjpe or err_max > max_body_error, 1, 0)
    truncated[w] = wp.where(terminated[w] == 0 and f >= clip_last[w], 1, 0)


def _check(name, arr, shape, dtype):
    if arr.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {arr.shape}")
    if arr.dtype != dtype:
        raise ValueError(f"{name}: expected dtype {dtype}, got {arr.dtype}")


def launch_observation(body_q, body_qd, body_com, ref, frame, clip_last, body_count, obs, device=None, version=OBSERVATION_VERSION):
    """Write observations (N, observation_size(B)), the first columns of ``obs``, for all worlds. ``ref`` = (pos, rot, vel, angvel) arrays;
    ``version`` one of :data:`OBSERVATION_VERSIONS`."""
    n = frame.shape[0]
    _check("body_q", body_q, (n * body_count,), wp.transform)
    # the columns after observation_size(B) belong to other kernels (kernels/lookahead.py)
    if obs.ndim != 2 or obs.shape[0] != n or obs.shape[1] < observation_size(body_count) or obs.dtype != wp.float32:
        raise ValueError(f"obs: expected float32 (n, >= {observation_size(body_count)}), got {obs.dtype} {obs.shape}")
    wp.launch(
        imitation_observation_kernel,
        dim=n,
        inputs=[body_q, body_qd, body_com, *ref, frame, clip_last, body_count, _angvel_ahead(version)],
        outputs=[obs],
        device=device,
    )


def launch_reward(body_q, body_qd, body_com, joints, ref, frame, clip_last, body_count, layout, gains, max_mpjpe, out, device=None,
                  max_speed=1.0e30, max_angvel=1.0e30, max_body_error=1.0e30, max_root_drift=0.0):
    """Reward terms, MPJPE, termination and truncation of all worlds.

    A world is terminated when its MPJPE (mean body position error, m) exceeds ``max_mpjpe`` or the
    error of any one body exceeds ``max_body_error`` (m). With ``max_root_drift`` > 0 the mean error is judged
    about the root instead: terminated when the pose error (mean over bodies of |(ref_b - ref_root) - (p_b -
    p_root)|, m) exceeds ``max_mpjpe`` or the root's position error exceeds ``max_root_drift`` (m) (or the worst
    body ``max_body_error``); the MPJPE written is the global one either way.

    A world with a non-finite state, or a body faster than ``max_speed`` (m/s, centre-of-mass
    speed) or spinning faster than ``max_angvel`` (rad/s), gets zero terms, MPJPE 2 x max_mpjpe
    and is terminated.

    Args:
        joints: (joint_q, joint_qd, joint_target_q, joint_target_qd) flat Newton arrays.
        layout: (coords_per_world, dofs_per_world, hinge_coord_start, hinge_dof_start).
        gains: (dof_ke, dof_kd, k_rot, k_pos, k_vel, k_angvel).
        out: (terms (N, K >= 5; columns 0-4 written here, all K zeroed for a failed world), mpjpe (N,),
            terminated (N,) int32, truncated (N,) int32).
    """
    n = frame.shape[0]
    _check("body_q", body_q, (n * body_count,), wp.transform)
    if out[0].ndim != 2 or out[0].shape[0] != n or out[0].shape[1] < len(REWARD_TERMS) or out[0].dtype != wp.float32:
        raise ValueError(f"terms: expected float32 (n, >= {len(REWARD_TERMS)}) with n = {n}, got {out[0].shape} {out[0].dtype}")
    dof_ke, dof_kd, k_rot, k_pos, k_vel, k_angvel = gains
    wp.launch(
        imitation_reward_kernel,
        dim=n,
        inputs=[body_q, body_qd, body_com, *joints, dof_ke, dof_kd, *ref, frame, clip_last, body_count, *layout,
                float(k_rot), float(k_pos), float(k_vel), float(k_angvel), float(max_mpjpe),
                float(max_speed), float(max_angvel), float(max_body_error), float(max_root_drift)],
        outputs=list(out),
        device=device,
    )


# ----------------------------------------------------------------------------------------------
# numpy reference (tests compare the kernels with it on random data)

_qmul, _qrot, _qinv = quat.multiply, quat.rotate, quat.conjugate


def rot6_numpy(q):
    """(..., 6) first two columns of the rotation matrix of unit quaternions (..., 4)."""
    return np.concatenate([_qrot(q, np.array([1.0, 0, 0])), _qrot(q, np.array([0, 1.0, 0]))], -1)


def heading_inverse_numpy(q_root):
    """(..., 4) rotation about +Z undoing the yaw of root orientations (..., 4) (see ``heading_inverse``)."""
    x = _qrot(q_root, np.array([1.0, 0, 0]))
    yaw = np.arctan2(x[..., 1], x[..., 0])
    return np.stack([np.zeros_like(yaw), np.zeros_like(yaw), np.sin(-yaw / 2), np.cos(-yaw / 2)], -1)


def _sim_state(body_q, body_qd, body_com, n, B):
    X = body_q.reshape(n, B, 7).astype(np.float64)
    qd = body_qd.reshape(n, B, 6).astype(np.float64)
    p, q = X[..., :3], X[..., 3:]
    om = qd[..., 3:]
    v = qd[..., :3] - np.cross(om, _qrot(q, body_com.reshape(n, B, 3)))
    return p, q, v, om


def observation_numpy(body_q, body_qd, body_com, ref, frame, clip_last, B, version=OBSERVATION_VERSION):
    """numpy twin of ``imitation_observation_kernel``; arrays as flat float numpy (transforms (N*B, 7))."""
    n = frame.shape[0]
    p, q, v, om = _sim_state(body_q, body_qd, body_com, n, B)
    rpos, rrot, rvel, rang = (np.asarray(a, np.float64).reshape(-1, B, a.shape[-1]) for a in ref)
    fn = np.minimum(frame + 1, clip_last)
    hinv = heading_inverse_numpy(q[:, 0])[:, None]
    root_p = p[:, :1]
    rq = rrot[fn]
    blocks = [
        rot6_numpy(_qmul(hinv, rq)), _qrot(hinv, rpos[fn] - root_p),
        rot6_numpy(_qmul(_qmul(hinv, _qmul(rq, _qinv(q))), _qinv(hinv))), _qrot(hinv, rpos[fn] - p),
        _qrot(hinv, rvel[fn] - v), _qrot(hinv, rang[np.minimum(frame + _angvel_ahead(version), clip_last)] - om),
        rot6_numpy(_qmul(hinv, q)), _qrot(hinv, p - root_p), _qrot(hinv, v), _qrot(hinv, om),
    ]
    return np.concatenate([p[:, 0, 2:3]] + [b.reshape(n, -1) for b in blocks], -1)


def reward_numpy(body_q, body_qd, body_com, joints, ref, frame, clip_last, B, layout, gains, max_mpjpe,
                 max_speed=np.inf, max_angvel=np.inf, max_body_error=np.inf, max_root_drift=0.0):
    """numpy twin of ``imitation_reward_kernel`` -> (terms (N,5), mpjpe (N,), terminated, truncated)."""
    n = frame.shape[0]
    cpw, dpw, hc, hd = layout
    ke, kd, k_rot, k_pos, k_vel, k_ang = gains
    p, q, v, om = _sim_state(body_q, body_qd, body_com, n, B)
    rpos, rrot, rvel, rang = (np.asarray(a, np.float64).reshape(-1, B, a.shape[-1]) for a in ref)
    dq = _qmul(rrot[frame], _qinv(q))
    ang = 2 * np.arccos(np.minimum(np.abs(dq[..., 3]) / np.linalg.norm(dq, axis=-1), 1.0))
    jq = joints[0].reshape(n, cpw)[:, hc:]
    jqd = joints[1].reshape(n, dpw)[:, hd:]
    jt = joints[2].reshape(n, cpw)[:, hc:]
    jtqd = joints[3].reshape(n, dpw)[:, hd:]
    tau = ke.reshape(n, dpw)[:, hd:] * (jt - jq) + kd.reshape(n, dpw)[:, hd:] * (jtqd - jqd)
    terms = np.stack([
        np.exp(-k_rot * np.mean(ang**2, -1)),
        np.exp(-k_pos * np.mean((rpos[frame] - p) ** 2, (-1, -2))),
        np.exp(-k_vel * np.mean((rvel[frame] - v) ** 2, (-1, -2))),
        np.exp(-k_ang * np.mean((rang[frame] - om) ** 2, (-1, -2))),
        -np.sum(np.abs(tau * jqd), -1),
    ], -1)
    body_error = np.linalg.norm(rpos[frame] - p, axis=-1)
    mpjpe = np.mean(body_error, -1)
    if max_root_drift > 0:
        root_error = rpos[frame][:, :1] - p[:, :1]
        pose_error = np.linalg.norm(rpos[frame] - p - root_error, axis=-1).mean(-1)
        judged = (pose_error > max_mpjpe) | (np.linalg.norm(root_error[:, 0], axis=-1) > max_root_drift)
    else:
        judged = mpjpe > max_mpjpe
    terminated = (judged | (body_error.max(-1) > max_body_error)).astype(np.int32)
    # a world with a non-finite or exploded state gets zero terms, MPJPE 2 x max and is terminated
    bad = ~(np.isfinite(p).all((-1, -2)) & np.isfinite(v).all((-1, -2)) & np.isfinite(om).all((-1, -2)) & np.isfinite(terms[:, 4]))
    with np.errstate(invalid="ignore"):
        bad |= (np.linalg.norm(v, axis=-1) > max_speed).any(-1) | (np.linalg.norm(om, axis=-1) > max_angvel).any(-1)
    terms[bad] = 0.0
    mpjpe = np.where(bad, 2.0 * max_mpjpe, mpjpe)
    terminated[bad] = 1
    truncated = ((terminated == 0) & (frame >= clip_last)).astype(np.int32)
    return terms, mpjpe, terminated, truncated
