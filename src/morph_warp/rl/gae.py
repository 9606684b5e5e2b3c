"""Generalised advantage estimation (Schulman et al. 2016)."""

from __future__ import annotations

import torch


def compute_gae(rewards: torch.Tensor, values: torch.Tensor, dones: torch.Tensor, last_values: torch.Tensor,
                gamma: float, lam: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Advantages and returns of a rollout.

    Args:
        rewards: (T, N) float reward of step t (time-out bootstrapping already added by the caller:
            ``reward += gamma * value(obs_t) * truncated``).
        values: (T, N) float critic value of the observation before step t.
        dones: (T, N) 1 where step t ended the episode (the next observation belongs to a new one).
        last_values: (N,) critic value of the observation after the last step.
        gamma: discount per step; lam: GAE lambda.

    Returns:
        (advantages (T, N), returns (T, N)) with returns = advantages + values, in reward units.
    """
    if rewards.shape != values.shape or rewards.shape != dones.shape or last_values.shape != rewards.shape[1:]:
        raise ValueError(f"shapes disagree: rewards {tuple(rewards.shape)}, values {tuple(values.shape)}, "
                         f"dones {tuple(dones.shape)}, last_values {tuple(last_values.shape)}")
    steps = rewards.shape[0]
    advantages = torch.zeros_like(values)
    next_advantage = torch.zeros_like(last_values)
    for t in reversed(range(steps)):
        # value of the state after step t: the next stored value, or the bootstrap value after the last step
        next_value = last_values if t == steps - 1 else values[t + 1]
        # 0 where the episode ended at step t: nothing flows back across an episode boundary
        not_done = 1.0 - dones[t].to(values.dtype)
        # one-step temporal-difference error
        delta = rewards[t] + gamma * not_done * next_value - values[t]
        # discounted, lambda-weighted sum of the TD errors from t to the episode's (or rollout's) end
        next_advantage = delta + gamma * lam * not_done * next_advantage
        advantages[t] = next_advantage
    # the critic's regression target: lambda-return
    returns = advantages + values
    return advantages, returns
