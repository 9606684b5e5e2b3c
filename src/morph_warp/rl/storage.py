"""Fixed-size buffer of one on-policy rollout."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

import torch

from morph_warp.rl.gae import compute_gae


@dataclass
class Batch:
    """One minibatch of flattened samples (B = samples in the minibatch), on the storage's device."""

    obs: torch.Tensor
    """(B, obs_dim) normalised observations the actions were taken at"""
    actions: torch.Tensor
    """(B, act_dim) sampled actions"""
    log_probs: torch.Tensor
    """(B,) log-probabilities of the actions under the collecting policy"""
    means: torch.Tensor
    """(B, act_dim) mean actions of the collecting policy"""
    values: torch.Tensor
    """(B,) critic values at collection time"""
    advantages: torch.Tensor
    """(B,) GAE advantages (normalised over the whole rollout by ``PPO.update``)"""
    returns: torch.Tensor
    """(B,) lambda-returns, the critic's targets"""


class RolloutStorage:
    """``steps`` transitions of ``N`` worlds, preallocated on ``device``.

    Tensors (T = steps): obs (T, N, obs_dim), actions and means (T, N, act_dim), log_probs, values, rewards,
    dones, advantages, returns (T, N), all float32. ``add`` fills one step; when full,
    ``compute_returns`` runs GAE and ``minibatches`` yields shuffled ``Batch`` es; ``clear`` starts over.
    """

    def __init__(self, steps: int, N: int, obs_dim: int, act_dim: int, device):
        self.steps, self.N, self.obs_dim, self.act_dim = int(steps), int(N), int(obs_dim), int(act_dim)
        self.device = torch.device(device)

        def z(*shape):
            return torch.zeros(*shape, dtype=torch.float32, device=self.device)

        self.obs = z(self.steps, self.N, self.obs_dim)
        self.actions = z(self.steps, self.N, self.act_dim)
        self.log_probs = z(self.steps, self.N)
        self.means = z(self.steps, self.N, self.act_dim)
        self.values = z(self.steps, self.N)
        self.rewards = z(self.steps, self.N)
        self.dones = z(self.steps, self.N)
        self.advantages = z(self.steps, self.N)
        self.returns = z(self.steps, self.N)
        self.step = 0

    @property
    def full(self) -> bool:
        return self.step == self.steps

    def clear(self) -> None:
        """Forget the stored rollout (the buffers are reused)."""
        self.step = 0

    def add(self, obs: torch.Tensor, actions: torch.Tensor, log_probs: torch.Tensor, values: torch.Tensor,
            rewards: torch.Tensor, dones: torch.Tensor, means: torch.Tensor) -> None:
        """Store one step: obs (N, obs_dim), actions (N, act_dim), log_probs, values, rewards, dones (N,),
        means (N, act_dim) the policy's mean actions (for the exact KL of the update)."""
        if self.step >= self.steps:
            raise RuntimeError(f"rollout storage is full ({self.steps} steps); call clear() first")
        t = self.step
        self.obs[t].copy_(obs)
        self.actions[t].copy_(actions)
        self.log_probs[t].copy_(log_probs)
        self.values[t].copy_(values)
        self.rewards[t].copy_(rewards)
        self.dones[t].copy_(dones)
        self.means[t].copy_(means)
        self.step += 1

    def compute_returns(self, last_values: torch.Tensor, gamma: float, lam: float) -> None:
        """Fill ``advantages`` and ``returns`` by GAE; ``last_values`` (N,) values after the last step."""
        if not self.full:
            raise RuntimeError(f"rollout holds {self.step} of {self.steps} steps")
        adv, ret = compute_gae(self.rewards, self.values, self.dones, last_values.to(self.values), gamma, lam)
        self.advantages.copy_(adv)
        self.returns.copy_(ret)

    def minibatches(self, count: int, epochs: int) -> Iterator[Batch]:
        """``epochs`` passes over the rollout, each a fresh permutation split into ``count`` minibatches.

        Samples beyond ``count * (T * N // count)`` in a permutation are skipped for that epoch.
        """
        total = self.steps * self.N
        size = total // count
        if size < 1:
            raise ValueError(f"{count} minibatches of a {total}-sample rollout")
        flat = (self.obs.view(total, self.obs_dim), self.actions.view(total, self.act_dim), self.log_probs.view(total),
                self.means.view(total, self.act_dim),
                self.values.view(total), self.advantages.view(total), self.returns.view(total))
        for _ in range(epochs):
            order = torch.randperm(total, device=self.device)
            for i in range(count):
                idx = order[i * size:(i + 1) * size]
                yield Batch(*(x[idx] for x in flat))
