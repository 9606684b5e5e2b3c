"""On-policy training loop: collect a rollout from a vector env, add extra rewards, GAE, PPO update."""

from __future__ import annotations

import math
import time
from typing import Callable, Sequence

import torch

from morph_warp.rl.config import PPOConfig
from morph_warp.rl.models import ActorCritic
from morph_warp.rl.normalizer import RunningNormalizer
from morph_warp.rl.ppo import PPO
from morph_warp.rl.protocol import VecEnv
from morph_warp.rl.storage import RolloutStorage

ExtraReward = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]
"""fn(obs_before (N, D), obs_after (N, D), done (N,)) -> (N,) unweighted reward of the step"""


class OnPolicyRunner:
    """Trains a PPO policy on ``env``; one ``run_iteration`` = one rollout + one update.

    Args:
        env: a ``VecEnv``. It is reset here, so episodes are counted from the start.
        cfg: PPO settings.
        device: where the model and rollout live (normally ``env.obs.device``); env tensors are
            moved to it (a no-op when they are already there).
        extra_rewards: list of ``(name, weight, fn)``; each step the runner adds ``weight * fn(...)``
            to the env's reward, with ``fn(obs_before, obs_after, done) -> (N,)`` on raw observations.
            ``obs_after`` of a done world is its new episode's first observation, so the runner zeroes
            the value of done worlds.

    Hooks for data-parallel training (None: a single process): ``grad_hook`` and ``kl_hook`` go to
    ``PPO``; ``normalizer_update(normalizer, obs)`` replaces ``normalizer.update(obs)`` each step
    (e.g. merges every process's observations of the step).

    The reward of step t stored for learning is env.reward + sum(weight * extra) (the "total"), plus
    ``gamma * value(obs_t) * truncated`` (time-out bootstrapping: a clip that ran out is not a failure).
    """

    def __init__(self, env: VecEnv, cfg: PPOConfig, device=None,
                 extra_rewards: Sequence[tuple[str, float, ExtraReward]] | None = None,
                 grad_hook=None, kl_hook=None, normalizer_update=None):
        self.env, self.cfg = env, cfg
        self.normalizer_update = normalizer_update
        self.device = torch.device(device) if device is not None else env.obs.device
        self.extra_rewards = [(str(n), float(w), fn) for n, w, fn in (extra_rewards or [])]
        names = list(env.term_names) + [n for n, _, _ in self.extra_rewards]
        if len(set(names)) != len(names):
            raise ValueError(f"reward term names must be unique, got {names}")
        self.reward_names = names
        obs_dim, act_dim, n = int(env.observation_size), int(env.action_size), int(env.world_count)
        self.actor_critic = ActorCritic(obs_dim, act_dim, cfg).to(self.device)
        self.normalizer = RunningNormalizer(obs_dim).to(self.device) if cfg.normalize_obs else None
        self.ppo = PPO(self.actor_critic, self.normalizer, cfg, grad_hook=grad_hook, kl_hook=kl_hook)
        self.storage = RolloutStorage(cfg.steps_per_env, n, obs_dim, act_dim, self.device)
        self.iteration = 0
        self.env_steps = 0
        env.reset()
        self._episode_return = torch.zeros(n, device=self.device)

    def normalize(self, obs: torch.Tensor) -> torch.Tensor:
        """``obs`` (N, D) normalised by the current statistics (unchanged when normalize_obs is off)."""
        obs = obs.to(self.device)
        return obs if self.normalizer is None else self.normalizer(obs)

    @torch.no_grad()
    def act_inference(self, obs: torch.Tensor) -> torch.Tensor:
        """Deterministic (mean) actions (N, A) for raw observations ``obs`` (N, D)."""
        return self.actor_critic.act_inference(self.normalize(obs))

    @torch.no_grad()
    def _collect(self) -> torch.Tensor:
        """Fill the storage with ``steps_per_env`` steps; returns per-iteration sums (see ``run_iteration``)."""
        env, cfg, dev, st = self.env, self.cfg, self.device, self.storage
        k_all = len(self.reward_names)
        # sums: [terms..., extras..., total, mpjpe, ended, ended_return, ended_length, ended_truncated]
        sums = torch.zeros(k_all + 6, device=dev, dtype=torch.float64)
        st.clear()
        for _ in range(cfg.steps_per_env):
            obs_before = env.obs.to(dev).clone()
            if self.normalizer is not None:
                if self.normalizer_update is None:
                    self.normalizer.update(obs_before)
                else:
                    self.normalizer_update(self.normalizer, obs_before)
            obs_n = self.normalize(obs_before)
            dist = self.actor_critic.distribution(obs_n)
            actions = dist.sample()
            log_probs = dist.log_prob(actions).sum(-1)
            values = self.actor_critic.value(obs_n)
            env.step(actions.to(env.actions.device))
            done = env.done.to(dev).float()
            truncated = env.truncated.to(dev).float()
            total = env.reward.to(dev).float().clone()
            step_terms = [env.terms.to(dev).float().mean(0)]
            for _, weight, fn in self.extra_rewards:
                extra = fn(obs_before, env.obs.to(dev), done).to(dev).float()
                # 0 for done worlds, and a non-finite value never reaches the returns (NaN * 0 would be NaN)
                extra = torch.where((done == 0) & torch.isfinite(extra), extra, torch.zeros_like(extra))
                total += weight * extra
                step_terms.append(extra.mean().view(1))
            self._episode_return += total
            ended_length = env.episode_length.to(dev).float()
            sums[:k_all] += torch.cat(step_terms)
            sums[k_all:] += torch.stack([
                total.mean(), env.mpjpe.to(dev).float().mean(), done.sum(), (self._episode_return * done).sum(),
                (ended_length * done).sum(), (truncated * done).sum()]).double()
            self._episode_return *= 1.0 - done
            st.add(obs_n, actions, log_probs, values, total + cfg.gamma * values * truncated, done, dist.mean)
        st.compute_returns(self.actor_critic.value(self.normalize(env.obs)), cfg.gamma, cfg.lam)
        return sums

    def run_iteration(self, train_actor: bool = True) -> dict[str, float]:
        """Collect one rollout, update the policy (only the critic with ``train_actor`` False), and return this
        iteration's statistics.

        Keys: ``iteration`` (1-based count of iterations run), ``env_steps`` (total world-steps so far),
        ``steps_per_s`` (world-steps per second of this iteration, collection + update), ``collect_s`` and
        ``update_s`` (wall seconds of the rollout and of the PPO update),
        ``reward/<name>`` (mean per-step unweighted value of each env term and extra reward),
        ``reward/total`` (mean per-step reward before time-out bootstrapping), ``episodes`` (episodes
        that ended in this iteration), ``episode_return`` (mean total reward summed over each ended
        episode; counted from this runner's start), ``episode_length`` (mean steps of the ended
        episodes), ``success_rate`` (share of ended episodes that ended by truncation, i.e. reached the
        end of the clip, rather than termination) — these three are nan when no episode ended —
        ``mpjpe_mm`` (mean per-step env.mpjpe in mm), and the ``PPO.update`` statistics.
        """
        start = time.perf_counter()
        self.actor_critic.train()
        sums = self._collect()
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)  # so collect_s / update_s split the wall time truly
        collected = time.perf_counter()
        ppo_stats = self.ppo.update(self.storage, train_actor=train_actor)
        sums = (sums / torch.tensor([self.cfg.steps_per_env] * (len(self.reward_names) + 2) + [1] * 4,
                                    device=sums.device, dtype=sums.dtype)).tolist()
        elapsed = time.perf_counter() - start
        steps = self.cfg.steps_per_env * int(self.env.world_count)
        self.iteration += 1
        self.env_steps += steps
        k = len(self.reward_names)
        stats: dict[str, float] = {"iteration": self.iteration, "env_steps": self.env_steps, "steps_per_s": steps / elapsed,
                                   "collect_s": collected - start, "update_s": start + elapsed - collected}
        stats.update({f"reward/{name}": sums[i] for i, name in enumerate(self.reward_names)})
        total, mpjpe, ended, ended_return, ended_length, ended_truncated = sums[k:]
        stats["reward/total"] = total
        stats["episodes"] = int(ended)
        stats["episode_return"] = ended_return / ended if ended else math.nan
        stats["episode_length"] = ended_length / ended if ended else math.nan
        stats["success_rate"] = ended_truncated / ended if ended else math.nan
        stats["mpjpe_mm"] = mpjpe * 1000.0
        stats.update(ppo_stats)
        return stats

    def state_dict(self) -> dict:
        """PPO state (model, normaliser, optimiser, learning rate) with ``iteration`` and ``env_steps``."""
        return {"ppo": self.ppo.state_dict(), "iteration": self.iteration, "env_steps": self.env_steps}

    def load_state_dict(self, state: dict) -> None:
        """Restore what ``state_dict`` returned (the env is not touched)."""
        self.ppo.load_state_dict(state["ppo"])
        self.iteration = int(state["iteration"])
        self.env_steps = int(state["env_steps"])
