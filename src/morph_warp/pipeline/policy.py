"""The trained imitation policy, loaded from a training checkpoint for refinement (no optimiser, no critic use).

A checkpoint is the ``checkpoint.pt`` that ``morph-warp train`` writes (:mod:`morph_warp.pipeline.checkpoint`),
read with ``torch.load(weights_only=True)``: ``runner -> ppo -> actor_critic`` (the ``ActorCritic``
weights), ``runner -> ppo -> normalizer`` (the ``RunningNormalizer`` buffers, or None when training did
not normalise observations) and ``config`` (the train/env/ppo/vae settings as plain dicts). The
environment settings the policy was trained with (PD gains, action mode and scale, rates, reward
constants) are restored from ``config["env"]`` so that refinement simulates the humanoid it learnt on.

The bundled default checkpoint is ``assets/default_policy.pt`` with its model card
``assets/default_policy.md`` (training data, iterations, hardware, hours, metrics); see
:func:`bundled_checkpoint`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch

from morph_warp.errors import InputError

DEFAULT_CHECKPOINT = "default_policy.pt"
DEFAULT_MODEL_CARD = "default_policy.md"


def bundled_checkpoint() -> Path | None:
    """The bundled default checkpoint ``assets/default_policy.pt``, or None when it is not installed."""
    from morph_warp.assets import asset_path

    path = asset_path(DEFAULT_CHECKPOINT)
    return path if path.is_file() else None


@dataclass
class Policy:
    """A trained imitation policy ready for inference.

    Attributes:
        actor_critic: the ``morph_warp.rl.models.ActorCritic`` (eval mode, on ``device``).
        normalizer: the observation ``RunningNormalizer`` (eval mode), or None.
        env_config: the ``EnvConfig`` of training (its world count and seed are the training run's).
        config: the checkpoint's full ``config`` dict (train/env/ppo/vae settings).
        path: the checkpoint file.
        iteration, env_steps: training progress at the checkpoint.
        device: torch device of the networks.
        final_learning_rate: the PPO learning rate when the checkpoint was written (None if not recorded).
    """

    actor_critic: object
    normalizer: object | None
    env_config: object
    config: dict
    path: Path
    iteration: int
    env_steps: int
    device: torch.device
    final_learning_rate: float | None = None

    @property
    def observation_size(self) -> int:
        return int(self.actor_critic.obs_dim)

    @property
    def action_size(self) -> int:
        return int(self.actor_critic.act_dim)

    @property
    def max_tilt_deg(self) -> float:
        """The preprocessing tilt threshold training used (degrees; 10 when the checkpoint does not say)."""
        return float(self.config.get("max_tilt_deg", 10.0))

    @torch.no_grad()
    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """Mean actions (N, act_dim) float32 for raw observations (N, obs_dim) (normalised here).

        The matrix products run in full float32 whatever torch's TF32 flag says (train turns it on for its own
        networks), so training's evaluation, refine, and a refine in the process that trained (``loop``) compute
        the same actions. On an H100 the flag alone changed which shared clips one policy completed, 7 or 8 of 14
        (benchmarks/RESULTS.md). A bf16 policy's layers still run in bfloat16 on CUDA (``PPOConfig.bf16``)."""
        tf32 = torch.backends.cuda.matmul.allow_tf32
        torch.backends.cuda.matmul.allow_tf32 = False
        try:
            x = obs.to(self.device, torch.float32)
            if self.normalizer is not None:
                x = self.normalizer(x)
            return self.actor_critic.act_inference(x)
        finally:
            torch.backends.cuda.matmul.allow_tf32 = tf32


def _layer_sizes(state: dict) -> tuple[int, int]:
    """(obs_dim, act_dim) from the actor's first weight and last bias."""
    weights = sorted((k for k in state if k.startswith("actor.") and k.endswith(".weight")), key=lambda k: int(k.split(".")[1]))
    if not weights:
        raise KeyError("no actor weights")
    last_bias = weights[-1].replace(".weight", ".bias")
    return int(state[weights[0]].shape[1]), int(state[last_bias].shape[0])


def load_policy(path, device="cpu") -> Policy:
    """Load the imitation policy of a training checkpoint.

    Args:
        path: a ``checkpoint.pt`` written by ``morph-warp train`` (or the bundled default).
        device: torch device for the networks ("cpu", "cuda", "cuda:N").

    Returns:
        A :class:`Policy` in eval mode.

    Raises:
        InputError: missing or unreadable file, not a training checkpoint, or weights that do not
            fit the networks its config describes.
    """
    from morph_warp.pipeline.checkpoint import load_checkpoint
    from morph_warp.pipeline.config_dicts import config_from_dict
    from morph_warp.rl.config import PPOConfig
    from morph_warp.rl.models import ActorCritic
    from morph_warp.rl.normalizer import RunningNormalizer
    from morph_warp.sim.env import EnvConfig, saved_env_values

    path = Path(path)
    if not path.is_file():
        raise InputError(path, "no such checkpoint file" if not path.exists() else "not a regular file")
    try:
        data = load_checkpoint(path)
    except ValueError as err:
        raise InputError(path, str(err).split("\n")[0]) from None
    except Exception as err:  # torch.load's errors for foreign or truncated files vary by version
        first_line = str(err).splitlines()[0] if str(err) else ""
        raise InputError(path, f"unreadable checkpoint ({type(err).__name__}: {first_line})") from None
    try:
        config = dict(data["config"])
        ppo_state = data["runner"]["ppo"]
        ppo_cfg = config_from_dict(PPOConfig, config.get("ppo"))
        env_cfg = config_from_dict(EnvConfig, saved_env_values(config.get("env")))
        obs_dim, act_dim = _layer_sizes(ppo_state["actor_critic"])
        model = ActorCritic(obs_dim, act_dim, ppo_cfg)
        # an exported policy file (scripts/export_policy.py) carries no critic: refinement never uses it
        weights = dict(ppo_state["actor_critic"])
        if not any(k.startswith("critic.") for k in weights):
            weights.update({f"critic.{k}": v for k, v in model.critic.state_dict().items()})
        model.load_state_dict(weights)
        normalizer = None
        if ppo_state.get("normalizer") is not None:
            normalizer = RunningNormalizer(obs_dim)
            normalizer.load_state_dict(ppo_state["normalizer"])
    except (KeyError, TypeError, ValueError, RuntimeError, IndexError) as err:
        problem = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise InputError(path, f"checkpoint does not hold a usable policy ({problem})") from None
    device = torch.device(device)
    model.to(device).eval()
    if normalizer is not None:
        normalizer.to(device).eval()
    return Policy(actor_critic=model, normalizer=normalizer, env_config=env_cfg, config=config, path=path,
                  iteration=int(data.get("iteration", 0)), env_steps=int(data.get("env_steps", 0)), device=device,
                  final_learning_rate=None if ppo_state.get("learning_rate") is None else float(ppo_state["learning_rate"]))
