"""Reinforcement learning layer (torch only): PPO with a fixed-covariance Gaussian policy.

- :mod:`morph_warp.rl.protocol` — ``VecEnv``, the vector-env surface the learner sees.
- :mod:`morph_warp.rl.config` — ``PPOConfig``.
- :mod:`morph_warp.rl.models` — ``ActorCritic`` MLPs.
- :mod:`morph_warp.rl.normalizer` — ``RunningNormalizer`` of observations.
- :mod:`morph_warp.rl.storage` — ``RolloutStorage`` of one rollout.
- :mod:`morph_warp.rl.gae` — ``compute_gae``.
- :mod:`morph_warp.rl.ppo` — ``PPO`` update.
- :mod:`morph_warp.rl.runner` — ``OnPolicyRunner``, the collect-and-update loop.
"""

from morph_warp.rl.config import PPOConfig
from morph_warp.rl.gae import compute_gae
from morph_warp.rl.models import ActorCritic
from morph_warp.rl.normalizer import RunningNormalizer
from morph_warp.rl.ppo import PPO
from morph_warp.rl.protocol import VecEnv
from morph_warp.rl.runner import OnPolicyRunner
from morph_warp.rl.storage import Batch, RolloutStorage

__all__ = ["PPOConfig", "compute_gae", "ActorCritic", "RunningNormalizer", "PPO", "VecEnv", "OnPolicyRunner",
           "Batch", "RolloutStorage"]
