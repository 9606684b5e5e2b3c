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
    """Simulate every clip of ``reference`` from frame 0 with the policy's mean action.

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
    from morph_warp.pipeline.refine import simulate

    sims, _ = simulate(reference, policy, device=device, batch=batch, seed=seed)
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
                          for name, ok, e, f in zip(reference.names, done, errors, survived)},
    }
