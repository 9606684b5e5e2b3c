"""The env that ``morph-warp refine`` simulates in, built the same way for the benchmarks that step it by hand
(``refine_speed.py``'s step decomposition, ``solver_tolerance.py``'s solver load)."""

from __future__ import annotations

import dataclasses


def refine_reference(motions, policy):
    """The reference arrays of ``motions`` as refine prepares them: preprocessed (Alg. 1, the policy's tilt bound)
    and resampled to the policy's control rate (``sim.reference.build_reference``)."""
    from morph_warp.motion.preprocess import preprocess
    from morph_warp.sim.reference import build_reference

    clips = [preprocess(m, policy.max_tilt_deg)[0] for m in motions]
    return build_reference(clips, float(policy.env_config.control_hz))


def refine_env(reference, policy, worlds: int, device: str, auto_reset: bool = False):
    """An ``ImitationEnv`` of ``worlds`` worlds on ``reference`` (:func:`refine_reference`) with refine's env settings
    (``pipeline.refine._env_config``). ``auto_reset`` True restarts a failed world at its clip's first frame, as
    training does, instead of simulating a fallen humanoid on as refine does."""
    from morph_warp.pipeline.refine import _env_config
    from morph_warp.sim.env import ImitationEnv

    config = _env_config(policy, worlds, 0)
    if auto_reset:
        config = dataclasses.replace(config, auto_reset=True)
    return ImitationEnv(reference, config, device=device)
