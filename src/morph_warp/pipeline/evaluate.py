"""Evaluation of a policy the way refinement uses it: every clip from its first frame, mean actions.

This is the measure of issue 4's target ("clips imitated to the end, mean MPJPE"), unlike the
training statistics, whose episodes start at random frames and sample actions.
"""

from __future__ import annotations

import numpy as np


def clip_mpjpe_m(sim) -> float:
    """Mean over the simulated frames of the mean body-origin distance to the reference (metres)."""
    from morph_warp.kernels.mpjpe import mpjpe_per_frame_numpy

    frames = sim.body_q.shape[0]
    return float(mpjpe_per_frame_numpy(sim.body_q[:, :, :3], sim.reference_pos[:frames]).mean())


def evaluate_clips(reference, policy, device="cpu", batch: int = 256, seed: int = 0) -> dict:
    """Simulate every clip of ``reference`` from frame 0 with the policy's mean action (in a new env; training's
    repeated evaluations keep one in a :class:`ClipEvaluator`).

    Args:
        reference: ``sim.reference.ReferenceClips`` at the policy rate.
        policy: a ``pipeline.policy.Policy`` (or the trainer's live networks wrapped in one).
        device: simulation device.
        batch: parallel worlds.
        seed: the env's random stream (nothing is sampled; kept for reproducibility of the env).

    Returns:
        dict: ``eval/completed`` (share of clips simulated to their end without termination),
        ``eval/mpjpe_mm`` (mean over clips of each clip's mean MPJPE over the frames it ran),
        ``eval/mpjpe_mm_completed`` (the same over the completed clips; None when none),
        ``eval/survived`` (mean over clips of the share of the clip's frames simulated before termination, 1 for a
        completed clip: how far the policy gets where it does not finish; a clip that fails early has a low MPJPE
        over its few frames, so MPJPE alone ranks such a policy too well), ``eval/clips``, and
        ``eval/per_clip``: {clip name: [completed (0/1), mpjpe mm, survived share]}.
    """
    return ClipEvaluator(reference, device=device, batch=batch, seed=seed)(policy)


class ClipEvaluator:
    """:func:`evaluate_clips` of one ``reference`` for one policy after another, in one env built at the first call
    and kept while the policies share an env config (a new one is built when it changes). Each call's results equal
    those of :func:`evaluate_clips` in a new env (its worlds restart from their reference states); the env's build
    and, on CUDA, its graph capture are paid once instead of at every evaluation of a training run."""

    def __init__(self, reference, device="cpu", batch: int = 256, seed: int = 0):
        self.reference, self.device, self.batch, self.seed = reference, device, int(batch), int(seed)
        self.env = None

    def __call__(self, policy) -> dict:
        from morph_warp.pipeline.refine import _env_config, simulate, simulation_env, simulation_worlds

        worlds = simulation_worlds(self.batch, self.reference.clip_count)
        if self.env is None or self.env.config != _env_config(policy, worlds, self.seed):
            self.env = simulation_env(self.reference, policy, self.device, worlds, self.seed)
        sims, _ = simulate(self.reference, policy, device=self.device, batch=self.batch, seed=self.seed, env=self.env)
        return _summary(self.reference.names, sims)


def _summary(names, sims) -> dict:
    """:func:`evaluate_clips`'s dict of simulated clips (in reference order, named ``names``)."""
    done = [not s.failed for s in sims]
    errors = [1000.0 * clip_mpjpe_m(s) for s in sims]
    kept = [e for e, ok in zip(errors, done) if ok]
    survived = [1.0 if ok else s.body_q.shape[0] / s.reference_pos.shape[0] for s, ok in zip(sims, done)]
    return {
        "eval/completed": float(np.mean(done)),
        "eval/mpjpe_mm": float(np.mean(errors)),
        "eval/mpjpe_mm_completed": float(np.mean(kept)) if kept else None,
        "eval/survived": float(np.mean(survived)),
        "eval/clips": len(sims),
        "eval/per_clip": {name: [int(ok), round(e, 1), round(f, 3)]
                          for name, ok, e, f in zip(names, done, errors, survived)},
    }
