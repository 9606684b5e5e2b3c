"""The imitation observation and reward in plain torch: the baseline ``benchmarks/kernels.py`` times
the fused Warp kernels of ``morph_warp.kernels.imitation`` against.

Same computation as ``observation_numpy`` and ``reward_numpy`` of that module (and as the kernels:
on a world whose simulated positions, velocities or joint power are not finite, the reward is the
kernels' fallback, all terms 0, MPJPE 2 * max_mpjpe, terminated), batched over worlds and bodies,
vectorised, on any torch device, in the inputs' float dtype (float32 in the benchmark).

Inputs are the flat layouts the kernels read, as torch tensors (``wp.to_torch`` of the Warp arrays
gives exactly these, zero-copy); N worlds, B bodies per world, F reference frames:
- body_q (N*B, 7) float: body transforms (px, py, pz, qx, qy, qz, qw), world Z-up, metres, unit xyzw quaternions.
- body_qd (N*B, 6) float: Newton twists (linear velocity of the centre of mass m/s, angular velocity rad/s), world.
- body_com (N*B, 3) float: centre of mass in the body frame, metres.
- ref = (pos (F*B, 3), rot (F*B, 4), vel (F*B, 3), angvel (F*B, 3)): reference body origin positions (m),
  orientations (xyzw), origin velocities (m/s) and angular velocities (rad/s), world frame.
- frame, clip_last (N,) integer: each world's library frame and the last frame of its clip.
- joints = (joint_q (N*C,), joint_qd (N*D,), joint_target (N*C,), joint_target_qd (N*D,)) flat Newton joint coordinates / DoFs.
- layout = (C coords per world, D dofs per world, first hinge coord, first hinge dof).
- gains = (dof_ke (N*D,), dof_kd (N*D,), k_rot, k_pos, k_vel, k_angvel).
"""

from __future__ import annotations

import torch


def _qmul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product of xyzw quaternions (..., 4), broadcasting."""
    ax, ay, az, aw = a.unbind(-1)
    bx, by, bz, bw = b.unbind(-1)
    return torch.stack([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ], -1)


def _qinv(q: torch.Tensor) -> torch.Tensor:
    """Inverse of xyzw quaternions (..., 4)."""
    return torch.cat([-q[..., :3], q[..., 3:]], -1) / (q * q).sum(-1, keepdim=True)


def _qrot(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate vectors v (..., 3) by xyzw quaternions q (..., 4), broadcasting."""
    u, s = q[..., :3], q[..., 3:]
    t = 2.0 * torch.linalg.cross(u, v)
    return v + s * t + torch.linalg.cross(u, t)


def _rot6(q: torch.Tensor) -> torch.Tensor:
    """(..., 4) xyzw -> (..., 6): q rotating +X then +Y (the first two columns of its matrix)."""
    x, y, z, w = q.unbind(-1)
    return torch.stack([
        1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + z * w), 2.0 * (x * z - y * w),
        2.0 * (x * y - z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z + x * w),
    ], -1)


def _heading_inv(q_root: torch.Tensor) -> torch.Tensor:
    """(N, 4) root orientations -> (N, 4) rotation about +Z undoing the yaw of the root's +X axis."""
    x, y, z, w = q_root.unbind(-1)
    yaw = torch.atan2(2.0 * (x * y + z * w), 1.0 - 2.0 * (y * y + z * z))
    zero = torch.zeros_like(yaw)
    return torch.stack([zero, zero, torch.sin(-0.5 * yaw), torch.cos(-0.5 * yaw)], -1)


def _sim_state(body_q, body_qd, body_com, n: int, B: int):
    """-> p (N,B,3) origins m, q (N,B,4), v (N,B,3) origin velocity m/s, om (N,B,3) rad/s."""
    X = body_q.view(n, B, 7)
    qd = body_qd.view(n, B, 6)
    p, q = X[..., :3], X[..., 3:]
    om = qd[..., 3:]
    v = qd[..., :3] - torch.linalg.cross(om, _qrot(q, body_com.view(n, B, 3)))
    return p, q, v, om


def _library(ref, B: int):
    return tuple(a.view(-1, B, a.shape[-1]) for a in ref)


def _observation(state, lib, frame, clip_last):
    p, q, v, om = state
    rpos, rrot, rvel, rang = lib
    n = p.shape[0]
    fn = torch.minimum(frame + 1, clip_last).long()
    hinv = _heading_inv(q[:, 0])[:, None]
    root_p = p[:, :1]
    rp, rq = rpos[fn], rrot[fn]
    d_rot = _qmul(_qmul(hinv, _qmul(rq, _qinv(q))), _qinv(hinv))
    blocks = (
        _rot6(_qmul(hinv, rq)), _qrot(hinv, rp - root_p),
        _rot6(d_rot), _qrot(hinv, rp - p),
        _qrot(hinv, rvel[fn] - v), _qrot(hinv, rang[fn] - om),
        _rot6(_qmul(hinv, q)), _qrot(hinv, p - root_p), _qrot(hinv, v), _qrot(hinv, om),
    )
    return torch.cat([p[:, 0, 2:3]] + [b.reshape(n, -1) for b in blocks], -1)


def _reward(state, lib, frame, clip_last, joints, layout, gains, max_mpjpe):
    p, q, v, om = state
    rpos, rrot, rvel, rang = lib
    n = p.shape[0]
    cpw, dpw, hc, hd = layout
    ke, kd, k_rot, k_pos, k_vel, k_ang = gains
    f = frame.long()
    dp = rpos[f] - p
    dq = _qmul(rrot[f], _qinv(q))
    ang = 2.0 * torch.acos(torch.clamp(dq[..., 3].abs() / dq.norm(dim=-1).clamp_min(1e-9), max=1.0))
    jq = joints[0].view(n, cpw)[:, hc:]
    jqd = joints[1].view(n, dpw)[:, hd:]
    jt = joints[2].view(n, cpw)[:, hc:]
    jtqd = joints[3].view(n, dpw)[:, hd:]
    tau = ke.view(n, dpw)[:, hd:] * (jt - jq) + kd.view(n, dpw)[:, hd:] * (jtqd - jqd)
    power = (tau * jqd).abs().sum(-1)
    terms = torch.stack([
        torch.exp(-k_rot * (ang * ang).mean(-1)),
        torch.exp(-k_pos * (dp * dp).mean((-1, -2))),
        torch.exp(-k_vel * ((rvel[f] - v) ** 2).mean((-1, -2))),
        torch.exp(-k_ang * ((rang[f] - om) ** 2).mean((-1, -2))),
        -power,
    ], -1)
    mpjpe = dp.norm(dim=-1).mean(-1)
    finite = torch.isfinite(torch.cat([p, v, om], -1)).all(-1).all(-1) & torch.isfinite(power)
    terms = torch.where(finite[:, None], terms, torch.zeros_like(terms))
    mpjpe = torch.where(finite, mpjpe, torch.full_like(mpjpe, 2.0 * max_mpjpe))
    terminated = ~finite | (mpjpe > max_mpjpe)
    truncated = ~terminated & (frame >= clip_last)
    return terms, mpjpe, terminated.to(torch.int32), truncated.to(torch.int32)


def observation_torch(body_q, body_qd, body_com, ref, frame, clip_last, body_count: int) -> torch.Tensor:
    """Observations of all worlds -> (N, 39 * B + 1), the layout of ``imitation.observation_numpy``
    (root height, then ten B-body blocks in the heading frame of each world's simulated root)."""
    n = frame.shape[0]
    state = _sim_state(body_q, body_qd, body_com, n, body_count)
    return _observation(state, _library(ref, body_count), frame, clip_last)


def reward_torch(body_q, body_qd, body_com, joints, ref, frame, clip_last, body_count: int, layout, gains,
                 max_mpjpe: float):
    """Reward terms and episode flags of all worlds, as ``imitation.reward_numpy``.

    Returns:
        terms (N, 5) float: rot, pos, vel, angvel (unscaled exp terms in [0, 1]), energy (-sum |tau qdot|, W);
        mpjpe (N,) float metres; terminated (N,) int32; truncated (N,) int32.
    """
    n = frame.shape[0]
    state = _sim_state(body_q, body_qd, body_com, n, body_count)
    return _reward(state, _library(ref, body_count), frame, clip_last, joints, layout, gains, max_mpjpe)


def imitation_torch(body_q, body_qd, body_com, joints, ref, frame, clip_last, body_count: int, layout, gains,
                    max_mpjpe: float):
    """Observation and reward together, the simulated body state unpacked once.

    Returns:
        (obs (N, 39 * B + 1), (terms, mpjpe, terminated, truncated)) as the two functions above.
    """
    n = frame.shape[0]
    state = _sim_state(body_q, body_qd, body_com, n, body_count)
    lib = _library(ref, body_count)
    obs = _observation(state, lib, frame, clip_last)
    return obs, _reward(state, lib, frame, clip_last, joints, layout, gains, max_mpjpe)
