"""Where a training iteration's time goes, on the training workload, beside the env-only rate of the same env.

    python benchmarks/train_breakdown.py --device cuda --worlds 8192 --motions data/mdm_dance data/mdm_text PROC/clips

Issue 4 asks for the end-to-end training rate and its ratio to the env-only benchmark. The env-only benchmark
(``env_throughput.py``) steps one clip with random actions, so its humanoids are mostly out of contact; a trained
policy keeps them on their feet, a heavier physics workload. This script measures both on one card in one process,
with what ``morph-warp train --init CHECKPOINT`` builds: the clips (preprocessed as training does), a Motion VAE
and its prior reward, the env with the checkpoint's settings, and the runner with the checkpoint's actor and
observation normaliser (the critic is new; its weights do not change the time).

1. ``train``: ``--iterations`` calls of ``OnPolicyRunner.run_iteration`` as training makes them (after one
   untimed warm-up): env steps/s, and the collection / PPO update split the runner reports.
2. ``train, timed parts``: as many more iterations with the device synchronised around every ``env.step`` and
   every prior-reward call, splitting collection into env.step (physics and env kernels), the prior reward, and
   the rest (normaliser, policy and critic forward, sampling, storage, bookkeeping). The synchronisation costs a
   little, so this iteration is slower than 1.
3. ``env only``: the same env (same clips and settings, a fresh one) stepped ``--env-steps`` times with random
   actions in [-1, 1], no learner (the env-only benchmark's case, on the training clips). The env under the
   policy's actions is part 2's env.step share: those actions cannot be computed ahead of the steps.

Every part records the physics workload (``_solver_load``: constraint rows per world, solver iterations).
Writes ``benchmarks/results/<--name>.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _mass_factor_choice import add_mass_factor_flag, chosen_mass_factor  # noqa: E402
from _report import environment, format_table, write_result  # noqa: E402
from _solver_load import SolverLoad  # noqa: E402
from env_throughput import bench_env, rows_and_iterations  # noqa: E402


def _timed_call(sync, fn, *args):
    """(fn(*args), wall seconds of the call with the device synchronised before and after)."""
    sync()
    t0 = time.perf_counter()
    out = fn(*args)
    sync()
    return out, time.perf_counter() - t0


class TimedEnv:
    """A ``VecEnv`` that forwards to ``env`` and adds the wall time of every ``step`` (device synchronised before
    and after) to ``seconds``; ``load`` (a ``SolverLoad``, replaceable) samples the solver's workload after each
    step."""

    def __init__(self, env, sync, load: SolverLoad):
        self._env, self._sync, self.load = env, sync, load
        self.seconds = 0.0

    def __getattr__(self, name):
        return getattr(self._env, name)

    def step(self, actions=None):
        out, seconds = _timed_call(self._sync, self._env.step, actions)
        self.seconds += seconds
        self.load.sample()
        return out


class TimedReward:
    """An extra-reward function (see ``OnPolicyRunner``) whose calls are timed like ``TimedEnv.step``."""

    def __init__(self, fn, sync):
        self._fn, self._sync = fn, sync
        self.seconds = 0.0

    def __call__(self, obs_before, obs_after, done):
        out, seconds = _timed_call(self._sync, self._fn, obs_before, obs_after, done)
        self.seconds += seconds
        return out


def training_inputs(args, policy):
    """(reference, vae): the ``--motions`` clips preprocessed as training does, and a Motion VAE trained on them for
    ``--vae-epochs`` only (its size, not its fit, sets the prior reward's cost); built once, shared by every part."""
    from morph_warp.cli.common import expand_inputs
    from morph_warp.pipeline.config_dicts import config_from_dict
    from morph_warp.pipeline.train import load_motions
    from morph_warp.prior import train_vae
    from morph_warp.prior.train import VAEConfig
    from morph_warp.sim.features import reference_feature_deltas
    from morph_warp.sim.reference import build_reference

    clips = load_motions(expand_inputs(args.motions), max_tilt_deg=policy.max_tilt_deg)
    reference = build_reference(clips, policy.env_config.control_hz)
    vae_cfg = dataclasses.replace(config_from_dict(VAEConfig, policy.config.get("vae")), epochs=args.vae_epochs, min_steps=0)
    vae, _ = train_vae(reference_feature_deltas(reference), vae_cfg, device=args.device, seed=0)
    return reference, vae


def ppo_config(policy, bf16: bool | None = None):
    """The checkpoint's ``PPOConfig``; ``bf16`` True or False sets its networks' precision (``PPOConfig.bf16``)
    whatever the checkpoint has, None keeps the checkpoint's."""
    from morph_warp.pipeline.config_dicts import config_from_dict
    from morph_warp.rl.config import PPOConfig

    cfg = config_from_dict(PPOConfig, policy.config.get("ppo"))
    return cfg if bf16 is None else dataclasses.replace(cfg, bf16=bool(bf16))


def build(args, policy, reference, vae, timed: bool, bf16: bool | None = None):
    """(runner, env, timers) as ``morph-warp train --init`` builds them: ``timers`` is (TimedEnv, TimedReward) or
    None. ``bf16`` True / False: the networks' layers in bfloat16 / float32 (``PPOConfig.bf16``); None: the
    checkpoint's setting."""
    import torch

    from morph_warp.prior import PriorReward
    from morph_warp.rl.runner import OnPolicyRunner
    from morph_warp.sim.env import ImitationEnv
    from morph_warp.sim.features import pose_feature_slice

    env_cfg = dataclasses.replace(policy.env_config, world_count=args.worlds, seed=0, auto_reset=True)
    env = ImitationEnv(reference, env_cfg, device=args.device)
    prior = PriorReward(vae, pose_feature_slice(env.body_count))
    timers = None
    if timed:
        sync = (lambda: torch.cuda.synchronize(env.obs.device)) if env.obs.device.type == "cuda" else (lambda: None)
        timers = (TimedEnv(env, sync, SolverLoad(env.worlds.solver, policy_steps(policy))), TimedReward(prior, sync))
        env_for_runner, prior = timers
    else:
        env_for_runner = env
    w_prior = float(policy.config.get("w_prior", 0.1))
    torch.manual_seed(0)
    runner = OnPolicyRunner(env_for_runner, ppo_config(policy, bf16), extra_rewards=[("prior", w_prior, prior)])
    runner.actor_critic.actor.load_state_dict(policy.actor_critic.actor.state_dict())
    if runner.normalizer is not None and policy.normalizer is not None:
        runner.normalizer.load_state_dict(policy.normalizer.state_dict())
    return runner, env, timers


def policy_steps(policy) -> int:
    """Env steps per world in one iteration (``steps_per_env`` of the checkpoint's PPO settings)."""
    return int(policy.config.get("ppo", {}).get("steps_per_env", 32))


def run_train(args, policy, reference, vae, timed: bool, bf16: bool | None = None) -> dict:
    """Part 1 (``timed`` False) or 2: means over ``--iterations`` iterations after one warm-up (``bf16`` True and
    False: part 4's two sides; None: the checkpoint's precision)."""
    runner, env, timers = build(args, policy, reference, vae, timed, bf16)
    runner.run_iteration()  # warm-up: graph capture, kernel loads, allocator
    if timers:  # count the timed iterations only
        timers[0].seconds = timers[1].seconds = 0.0
        timers[0].load = SolverLoad(env.worlds.solver, args.iterations * policy_steps(policy))
    stats = [runner.run_iteration() for _ in range(args.iterations)]
    n = len(stats)
    out = {"steps_per_s": sum(s["steps_per_s"] for s in stats) / n,
           "collect_s": sum(s["collect_s"] for s in stats) / n,
           "update_s": sum(s["update_s"] for s in stats) / n,
           "episode_length": [s["episode_length"] for s in stats],
           "success_rate": [s["success_rate"] for s in stats]}
    if timers:
        out["env_step_s"] = timers[0].seconds / n
        out["prior_s"] = timers[1].seconds / n
        out["rest_of_collect_s"] = out["collect_s"] - out["env_step_s"] - out["prior_s"]
        out["solver_load"] = timers[0].load.summary()
    del runner, env, timers
    gc.collect()
    return out


def run_env_only(args, policy, reference) -> dict:
    """Part 3: the training env (the policy's settings) stepped with random actions, no learner: the env-only
    benchmark's ``bench_env`` on the training clips."""
    settings = {k: v for k, v in dataclasses.asdict(policy.env_config).items() if k not in ("world_count", "seed")}
    out = bench_env(args.worlds, args.device, args.env_steps, reference, **{**settings, "auto_reset": True})
    gc.collect()
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--motions", nargs="+", required=True, help="motion files or folders (the training clips)")
    p.add_argument("--checkpoint", default=None, help="policy to start from (default: the bundled policy)")
    p.add_argument("--device", default="cuda", help="simulation and learner device (default cuda)")
    p.add_argument("--worlds", type=int, default=8192, help="parallel worlds (default 8192)")
    p.add_argument("--iterations", type=int, default=5, help="timed training iterations per part (default 5)")
    p.add_argument("--env-steps", type=int, default=200, help="timed steps of the env-only part (default 200)")
    p.add_argument("--vae-epochs", type=int, default=1, help="Motion VAE epochs before timing (default 1)")
    p.add_argument("--bf16", action="store_true",
                   help="also time training with the networks' layers in bfloat16 and in float32 side by side "
                        "(PPOConfig.bf16, set whatever the checkpoint has; CUDA only)")
    add_mass_factor_flag(p)
    p.add_argument("--name", default="train_breakdown", help="results file benchmarks/results/NAME.json")
    args = p.parse_args()

    import torch
    import warp as wp

    from morph_warp.pipeline.policy import bundled_checkpoint, load_policy

    wp.config.enable_backward = False
    wp.config.log_level = wp.LOG_WARNING
    torch.backends.cuda.matmul.allow_tf32 = True  # as training sets it (TrainConfig.tf32)
    checkpoint = args.checkpoint or bundled_checkpoint()
    policy = load_policy(checkpoint, device=args.device)
    policy = chosen_mass_factor(policy, args.mass_factor)

    reference, vae = training_inputs(args, policy)
    train = run_train(args, policy, reference, vae, timed=False)
    timed = run_train(args, policy, reference, vae, timed=True)
    env_only = run_env_only(args, policy, reference)
    # both sides run here: part 1 has the checkpoint's precision, which may already be bf16
    full = run_train(args, policy, reference, vae, timed=False, bf16=False) if args.bf16 else None
    half = run_train(args, policy, reference, vae, timed=False, bf16=True) if args.bf16 else None

    steps = args.worlds * policy_steps(policy)
    it_timed = timed["collect_s"] + timed["update_s"]
    header = ["part", "s per iteration", "share of the timed iteration", "env steps/s at this rate", "rows / solver its"]
    rows = [["train (as training runs)", train["collect_s"] + train["update_s"], "-", train["steps_per_s"], "-"],
            ["  collection", train["collect_s"], "-", steps / train["collect_s"], "-"],
            ["  PPO update", train["update_s"], "-", "-", "-"],
            ["train, timed parts", it_timed, "100%", steps / it_timed, rows_and_iterations(timed)],
            ["  env.step (policy actions)", timed["env_step_s"], f"{100 * timed['env_step_s'] / it_timed:.1f}%",
             steps / timed["env_step_s"], rows_and_iterations(timed)],
            ["  prior reward", timed["prior_s"], f"{100 * timed['prior_s'] / it_timed:.1f}%", "-", "-"],
            ["  rest of collection", timed["rest_of_collect_s"], f"{100 * timed['rest_of_collect_s'] / it_timed:.1f}%", "-", "-"],
            ["  PPO update", timed["update_s"], f"{100 * timed['update_s'] / it_timed:.1f}%", "-", "-"],
            ["env only, random actions", steps / env_only["steps_per_s"], "-", env_only["steps_per_s"], rows_and_iterations(env_only)]]
    for name, part in (("float32", full), ("bf16", half)):
        if part is not None:
            rows += [[f"train, networks in {name}", part["collect_s"] + part["update_s"], "-", part["steps_per_s"], "-"],
                     ["  collection", part["collect_s"], "-", steps / part["collect_s"], "-"],
                     ["  PPO update", part["update_s"], "-", "-", "-"]]
    print(format_table(header, rows))
    ratio = train["steps_per_s"] / env_only["steps_per_s"]
    like = train["steps_per_s"] / (steps / timed["env_step_s"])
    print(f"training / env-only (random actions): {ratio:.3f}; training / env.step under the policy: {like:.3f}")
    if half is not None:
        print(f"training with bf16 networks / float32: {half['steps_per_s'] / full['steps_per_s']:.3f} "
              f"(PPO update {half['update_s']:.3f} s against {full['update_s']:.3f})")
    payload = {"benchmark": "train_breakdown", **environment(args.device), "checkpoint": Path(checkpoint).name,
               "dense_mass_factor": policy.env_config.dense_mass_factor,
               "worlds": args.worlds, "iterations": args.iterations, "steps_per_iteration": steps,
               "clips": int(reference.clip_count), "train": train, "train_timed": timed, "env_only_random": env_only,
               "train_over_env_only": ratio, "train_over_env_step_under_policy": like, "train_fp32": full,
               "train_bf16": half, "checkpoint_bf16": bool(ppo_config(policy).bf16)}
    print("wrote", write_result(args.name, payload))
    return 0


if __name__ == "__main__":
    sys.exit(main())
