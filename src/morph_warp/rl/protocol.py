"""The vector-environment surface the learner sees (``morph_warp.sim.env.ImitationEnv`` has it).

The rl layer never imports the simulator: anything with these attributes can be trained.
"""

from __future__ import annotations

from typing import Protocol, Sequence, runtime_checkable

import torch


@runtime_checkable
class VecEnv(Protocol):
    """N worlds stepped together; every tensor lives on one device and may be a view that ``step`` overwrites.

    Attributes (N = world_count, D = observation_size, A = action_size, K = len(term_names)):
        obs: (N, D) float32 observation of the current step. After ``step``, a world that was done
            holds the first observation of its new episode (done worlds are reset inside ``step``).
        actions: (N, A) float32 action buffer ``step`` reads.
        reward: (N,) float32 reward of the last step (weighted sum of ``terms``).
        terms: (N, K) float32 unweighted reward terms of the last step, named by ``term_names``.
        mpjpe: (N,) float32 mean body position error of the last step, metres.
        terminated: (N,) int32, 1 where the last step ended an episode by failure.
        truncated: (N,) int32, 1 where the last step ended an episode by time-out (never with terminated).
        done: (N,) int32, terminated or truncated.
        episode_return: (N,) float32 and episode_length: (N,) int32 of each world's current episode
            (for a world done in the last step: of the episode that just ended).
    """

    world_count: int
    observation_size: int
    action_size: int
    term_names: Sequence[str]
    obs: torch.Tensor
    actions: torch.Tensor
    reward: torch.Tensor
    terms: torch.Tensor
    mpjpe: torch.Tensor
    terminated: torch.Tensor
    truncated: torch.Tensor
    done: torch.Tensor
    episode_return: torch.Tensor
    episode_length: torch.Tensor

    def reset(self) -> torch.Tensor:
        """Start a new episode in every world; returns ``obs`` (N, D)."""
        ...

    def step(self, actions: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Apply ``actions`` (N, A) for one step; returns ``(obs, reward, done)``."""
        ...
