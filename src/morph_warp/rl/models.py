"""Actor-critic MLPs with a Gaussian policy of fixed diagonal standard deviation."""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.distributions import Normal

from morph_warp.rl.config import PPOConfig


def mlp(in_dim: int, hidden: tuple[int, ...], out_dim: int, out_gain: float) -> nn.Sequential:
    """Linear layers of widths ``hidden`` with ELU between them; orthogonal weights, zero biases.

    Hidden layers use gain sqrt(2); the output layer ``out_gain`` (small for the actor, so the
    initial mean action is near zero).
    """
    layers: list[nn.Module] = []
    dims = (in_dim, *hidden)
    for a, b in zip(dims[:-1], dims[1:]):
        layers += [nn.Linear(a, b), nn.ELU()]
    layers.append(nn.Linear(dims[-1], out_dim))
    for i, layer in enumerate(m for m in layers if isinstance(m, nn.Linear)):
        gain = out_gain if i == len(hidden) else math.sqrt(2.0)
        nn.init.orthogonal_(layer.weight, gain=gain)
        nn.init.zeros_(layer.bias)
    return nn.Sequential(*layers)


class ActorCritic(nn.Module):
    """Policy N(mu(obs), diag(std^2)) with ``std`` a fixed buffer, and a state-value critic.

    Inputs are observations already normalised by the caller (``RunningNormalizer``), shape (N, obs_dim)
    float32. Actions are (N, act_dim) float32 in the env's action units. With ``cfg.bf16`` the layers run in
    bfloat16 on CUDA inputs (``torch.autocast``); the means and values come out float32 either way.
    """

    def __init__(self, obs_dim: int, act_dim: int, cfg: PPOConfig):
        super().__init__()
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        self.bf16 = bool(cfg.bf16)
        self.actor = mlp(self.obs_dim, cfg.actor_hidden, self.act_dim, out_gain=0.01)
        self.critic = mlp(self.obs_dim, cfg.critic_hidden, 1, out_gain=1.0)
        self.register_buffer("std", torch.full((self.act_dim,), float(cfg.action_std)))

    def _run(self, net: nn.Module, obs: torch.Tensor) -> torch.Tensor:
        """``net(obs)`` as float32, its layers in bfloat16 where ``bf16`` is on and ``obs`` is on CUDA."""
        if self.bf16 and obs.is_cuda:
            with torch.autocast(device_type="cuda", dtype=torch.bfloat16):
                return net(obs).float()
        return net(obs)

    def distribution(self, obs: torch.Tensor) -> Normal:
        """The action distribution for ``obs`` (N, obs_dim): independent normals of mean (N, act_dim) and ``std``."""
        mean = self.act_inference(obs)
        return Normal(mean, self.std.expand_as(mean), validate_args=False)

    def act(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Sample actions (N, act_dim) and their log-probabilities (N,) (summed over action dimensions)."""
        dist = self.distribution(obs)
        actions = dist.sample()
        return actions, dist.log_prob(actions).sum(-1)

    def act_inference(self, obs: torch.Tensor) -> torch.Tensor:
        """The mean action (N, act_dim) float32: the deterministic policy used after training."""
        return self._run(self.actor, obs)

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        """State value (N,) of ``obs`` (N, obs_dim), in reward units (discounted return)."""
        return self._run(self.critic, obs).squeeze(-1)
