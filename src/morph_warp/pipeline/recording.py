"""Rollout recordings for the rerun viewer (``.rrd``): reference and simulated skeletons, contacts, rewards.

:func:`trace_rollout` steps an imitation environment with a policy and gathers a
:class:`RolloutTrace` (numpy arrays); :func:`write_rrd` writes a trace to a file with a plain
``rr.RecordingStream(...).save(path)`` (no viewer, no server). ``morph-warp view FILE.rrd`` opens it.

Entity paths (``w`` the env's world index):
    ``world_<w>``                     static ``Transform3D``: worlds spaced ``world_spacing_m`` apart along x
    ``world_<w>/reference``           static ``Transform3D``: the reference drawn ``reference_offset_m`` to the side (+y)
    ``world_<w>/reference/joints``    ``Points3D`` (24) reference body origins
    ``world_<w>/reference/bones``     ``LineStrips3D`` (23 parent-child segments)
    ``world_<w>/simulated/joints``    ``Points3D`` (24) simulated body origins
    ``world_<w>/simulated/bones``     ``LineStrips3D``
    ``world_<w>/simulated/contacts``  ``Points3D`` lowest points of the four foot/toe shapes that are below
                                      ``contact_height_m`` (2 cm) above the floor (empty when none is)
    ``world_<w>/reward/<term>``       ``Scalars`` each reward term (unweighted) and ``total``
    ``world_<w>/mpjpe_mm``            ``Scalars`` the env's MPJPE, mm
Timelines: ``step`` (policy step index) and ``time`` (seconds, step / fps).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from morph_warp.atomic import atomic_path

REFERENCE_COLOR = (90, 150, 255)
SIMULATED_COLOR = (255, 140, 40)
CONTACT_COLOR = (230, 30, 30)


@dataclass
class RolloutTrace:
    """T recorded policy steps of W worlds. World frame Z-up, metres.

    Attributes:
        reference_pos: (T, W, 24, 3) float32 reference body origins at the frame being imitated.
        simulated_body_q: (T, W, 24, 7) float32 simulated body transforms (px, py, pz, qx, qy, qz, qw).
        rewards: (T, W, K) float32 reward terms of the step taken from that pose (unweighted, then total).
        reward_names: the K term names.
        mpjpe_mm: (T, W) float32 MPJPE after that step, mm.
        world_ids: (W,) the env worlds recorded.
        parents: (24,) int parent body of each body (-1 for the root), for the bones.
        fps: policy rate (Hz).
    """

    reference_pos: np.ndarray
    simulated_body_q: np.ndarray
    rewards: np.ndarray
    reward_names: tuple
    mpjpe_mm: np.ndarray
    world_ids: tuple
    parents: np.ndarray
    fps: float

    def __post_init__(self):
        t, w = self.reference_pos.shape[:2]
        checks = (
            (self.reference_pos.shape[2:] == (len(self.parents), 3), "reference_pos"),
            (self.simulated_body_q.shape == (t, w, len(self.parents), 7), "simulated_body_q"),
            (self.rewards.shape == (t, w, len(self.reward_names)), "rewards"),
            (self.mpjpe_mm.shape == (t, w), "mpjpe_mm"),
            (len(self.world_ids) == w, "world_ids"),
        )
        for ok, name in checks:
            if not ok:
                raise ValueError(f"RolloutTrace.{name} has an inconsistent shape")

    @property
    def step_count(self) -> int:
        return int(self.reference_pos.shape[0])


def bone_segments(positions: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """(J-1, 2, 3) parent-to-child segments of joint positions (J, 3), one per non-root joint."""
    children = np.nonzero(np.asarray(parents) >= 0)[0]
    return np.stack([positions[np.asarray(parents)[children]], positions[children]], axis=1)


def contact_points(body_q: np.ndarray, height_m: float = 0.02, shapes=None) -> list[np.ndarray]:
    """Per frame, the lowest points (k, 3) of the foot/toe collision shapes lower than ``height_m`` above z = 0.

    Args:
        body_q: (T, 24, 7) body transforms, Z-up metres, quaternions xyzw.
        height_m: contact threshold, metres.
        shapes: the humanoid's collision shapes (default ``smpl_body_shapes()``, the simulated humanoid's).
    """
    from morph_warp.motion.body_shapes import smpl_body_shapes
    from morph_warp.motion.surface import foot_lowest_points

    feet = foot_lowest_points(shapes or smpl_body_shapes(), np.asarray(body_q, np.float64))  # (T, 4, 3)
    return [f[f[:, 2] < height_m].astype(np.float32) for f in feet]


def write_rrd(trace: RolloutTrace, path, app_id: str = "morph-warp-train", world_spacing_m: float = 3.0,
              reference_offset_m: float = 1.0, contact_height_m: float = 0.02) -> Path:
    """Write ``trace`` to the ``.rrd`` file ``path`` (atomically; entity layout in the module docstring)."""
    import rerun as rr

    path = Path(path)
    rec = rr.RecordingStream(app_id)
    with atomic_path(path) as tmp:
        rec.save(tmp)
        rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for k, w in enumerate(trace.world_ids):
            rec.log(f"world_{w}", rr.Transform3D(translation=[world_spacing_m * k, 0.0, 0.0]), static=True)
            rec.log(f"world_{w}/reference", rr.Transform3D(translation=[0.0, reference_offset_m, 0.0]), static=True)
        contacts = [contact_points(trace.simulated_body_q[:, k], contact_height_m) for k in range(len(trace.world_ids))]
        for t in range(trace.step_count):
            rec.set_time("step", sequence=t)
            rec.set_time("time", duration=t / trace.fps)
            for k, w in enumerate(trace.world_ids):
                ref, sim = trace.reference_pos[t, k], trace.simulated_body_q[t, k, :, :3]
                for name, pos, color in (("reference", ref, REFERENCE_COLOR), ("simulated", sim, SIMULATED_COLOR)):
                    rec.log(f"world_{w}/{name}/joints", rr.Points3D(pos, radii=0.025, colors=color))
                    rec.log(f"world_{w}/{name}/bones", rr.LineStrips3D(bone_segments(pos, trace.parents), radii=0.012, colors=color))
                rec.log(f"world_{w}/simulated/contacts", rr.Points3D(contacts[k][t].reshape(-1, 3), radii=0.03, colors=CONTACT_COLOR))
                for i, name in enumerate(trace.reward_names):
                    rec.log(f"world_{w}/reward/{name}", rr.Scalars(float(trace.rewards[t, k, i])))
                rec.log(f"world_{w}/mpjpe_mm", rr.Scalars(float(trace.mpjpe_mm[t, k])))
        rec.flush()
        rec.disconnect()
    return path


def trace_rollout(env, act, steps: int, world_ids, extra_rewards=()) -> RolloutTrace:
    """Start every world of ``env`` at the first frame of a clip (world w: clip w mod C), step them
    ``steps`` times with ``act``, and record the worlds ``world_ids``.

    Args:
        env: an ``ImitationEnv`` (its ``reference``, ``state``, ``frame`` and torch views are read).
        act: ``fn(obs (N, D) tensor) -> actions (N, A)`` (e.g. ``OnPolicyRunner.act_inference``).
        steps: policy steps to record (>= 1).
        world_ids: env worlds to record.
        extra_rewards: ``(name, weight, fn)`` as for ``OnPolicyRunner`` (e.g. the prior reward); their
            unweighted values (zero in done worlds) are recorded after the env's terms, and their weighted
            values are added to ``total``.

    The pose recorded at step t is the one the policy acts from; the rewards and MPJPE recorded at t
    are those of that action's step. Worlds whose episode ends are reset by the env (``auto_reset``)
    and go on with a sampled clip.
    """
    import torch

    from morph_warp.motion.skeleton import smpl_skeleton

    if steps < 1:
        raise ValueError("steps must be >= 1")
    ids = [int(w) for w in world_ids]
    n, b = env.world_count, env.body_count
    names = tuple(env.term_names) + tuple(name for name, _, _ in extra_rewards) + ("total",)
    ref_pos, sim_q, rewards, mpjpe = [], [], [], []
    env.start_clips(np.arange(n) % env.reference.clip_count)
    with torch.no_grad():
        for _ in range(steps):
            frames = env.frame.cpu().numpy()[ids]
            ref_pos.append(env.reference.body_pos[frames])
            sim_q.append(env.state.body_q.numpy().reshape(n, b, 7)[ids])
            obs_before = env.obs.clone()
            env.step(act(obs_before))
            done = env.done.float()
            total = env.reward.float().clone()
            columns = [env.terms.float()]
            for _, weight, fn in extra_rewards:
                extra = fn(obs_before, env.obs, done).float() * (1.0 - done)
                total += weight * extra
                columns.append(extra[:, None])
            columns.append(total[:, None])
            rewards.append(torch.cat(columns, 1)[ids].cpu().numpy())
            mpjpe.append(env.mpjpe[ids].cpu().numpy() * 1000.0)
    return RolloutTrace(
        reference_pos=np.stack(ref_pos).astype(np.float32),
        simulated_body_q=np.stack(sim_q).astype(np.float32),
        rewards=np.stack(rewards).astype(np.float32),
        reward_names=names,
        mpjpe_mm=np.stack(mpjpe).astype(np.float32),
        world_ids=tuple(ids),
        parents=np.asarray(smpl_skeleton().parents),
        fps=float(env.config.control_hz),
    )
