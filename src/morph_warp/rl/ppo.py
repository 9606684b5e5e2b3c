"""The PPO update: clipped surrogate objective, value regression, minibatch epochs, Adam."""

from __future__ import annotations

import torch
from torch import nn
from torch.distributions import Normal, kl_divergence

from morph_warp.rl.config import PPOConfig
from morph_warp.rl.models import ActorCritic
from morph_warp.rl.normalizer import RunningNormalizer
from morph_warp.rl.storage import Batch, RolloutStorage

# bounds of the adaptive learning rate (desired_kl set)
_MIN_LR, _MAX_LR = 1e-6, 1e-2


class PPO:
    """Optimises ``actor_critic`` on rollouts; ``normalizer`` is held here so it is saved with the model.

    The normaliser is updated by whoever collects the rollout (``OnPolicyRunner``); the stored
    observations are already normalised, so the update sees exactly what the actions were taken at.

    Hooks for data-parallel training (None: a single process): ``grad_hook(params)`` runs after each
    minibatch's ``backward`` and before gradient clipping (e.g. averages the gradients over processes);
    ``kl_hook(kl)`` maps a minibatch's approx-KL (0-d tensor) to the KL the adaptive learning rate
    uses (e.g. its mean over processes).
    """

    def __init__(self, actor_critic: ActorCritic, normalizer: RunningNormalizer | None, cfg: PPOConfig,
                 grad_hook=None, kl_hook=None):
        self.actor_critic, self.normalizer, self.cfg = actor_critic, normalizer, cfg
        self.grad_hook, self.kl_hook = grad_hook, kl_hook
        self.learning_rate = float(cfg.learning_rate)
        self.optimizer = torch.optim.Adam(actor_critic.parameters(), lr=self.learning_rate)

    def losses(self, batch: Batch) -> dict[str, torch.Tensor]:
        """Loss terms of one minibatch (scalar tensors; ``loss`` carries the gradient).

        Returns ``loss`` = surrogate_loss + value_coef * value_loss, ``surrogate_loss`` (negated clipped
        objective), ``value_loss`` (mean squared error to the returns), ``approx_kl`` (mean over the
        batch's states of the exact KL(old || new) of the two Gaussians, from the stored means; summed
        over action dimensions) and ``clip_fraction`` (share of samples with |r - 1| > clip, r the
        probability ratio new / old).
        """
        cfg = self.cfg
        dist = self.actor_critic.distribution(batch.obs)
        log_probs = dist.log_prob(batch.actions).sum(-1)
        values = self.actor_critic.value(batch.obs)
        ratio = torch.exp(log_probs - batch.log_probs)
        unclipped = ratio * batch.advantages
        clipped = ratio.clamp(1.0 - cfg.clip, 1.0 + cfg.clip) * batch.advantages
        surrogate_loss = -torch.minimum(unclipped, clipped).mean()
        value_loss = (batch.returns - values).square().mean()
        with torch.no_grad():
            old = Normal(batch.means, self.actor_critic.std.expand_as(batch.means), validate_args=False)
            approx_kl = kl_divergence(old, dist).sum(-1).mean()
            clip_fraction = ((ratio - 1.0).abs() > cfg.clip).float().mean()
        return {"loss": surrogate_loss + cfg.value_coef * value_loss, "surrogate_loss": surrogate_loss,
                "value_loss": value_loss, "approx_kl": approx_kl, "clip_fraction": clip_fraction}

    def _set_learning_rate(self, lr: float) -> None:
        self.learning_rate = lr
        for group in self.optimizer.param_groups:
            group["lr"] = lr

    def update(self, storage: RolloutStorage, train_actor: bool = True) -> dict[str, float]:
        """``epochs`` x ``minibatches`` Adam steps on a full rollout whose returns are computed.

        ``train_actor`` False: only the value loss is optimised; the actor, its Adam state and the learning
        rate stay as they are (a fresh critic under a trained actor: ``train --init``).

        Advantages are normalised (zero mean, unit variance) over the whole rollout first, in place.
        With ``desired_kl`` set, each minibatch divides the learning rate by 1.5 when its KL exceeds
        2 x desired_kl and multiplies it by 1.5 when it is under desired_kl / 2.

        Returns means over the minibatches of ``value_loss``, ``surrogate_loss``, ``approx_kl``,
        ``clip_fraction``; ``explained_variance`` = 1 - Var(returns - values) / Var(returns) of the
        collection-time values (nan when the returns are constant); ``learning_rate`` after the update, and
        ``learning_rate_mean`` / ``learning_rate_max`` over its Adam steps. With ``desired_kl`` these differ: the
        rate climbs while the policy is still near the rollout's (the first minibatches of every update) and
        falls back once the KL passes the target, so its value after the update understates the steps taken.
        """
        cfg = self.cfg
        with torch.no_grad():
            returns, values = storage.returns.flatten(), storage.values.flatten()
            explained_variance = 1.0 - (returns - values).var() / returns.var()
            adv = storage.advantages
            adv.sub_(adv.mean()).div_(adv.std() + 1e-8)
        keys = ("value_loss", "surrogate_loss", "approx_kl", "clip_fraction")
        sums = torch.zeros(len(keys), device=storage.device)
        step_rates = []  # the learning rate of every Adam step
        params = list(self.actor_critic.parameters())
        for batch in storage.minibatches(cfg.minibatches, cfg.epochs):
            out = self.losses(batch)
            if not train_actor:
                out["loss"] = cfg.value_coef * out["value_loss"]
            elif cfg.desired_kl is not None:
                kl = (out["approx_kl"] if self.kl_hook is None else self.kl_hook(out["approx_kl"])).item()
                if kl > 2.0 * cfg.desired_kl:
                    self._set_learning_rate(max(_MIN_LR, self.learning_rate / 1.5))
                elif 0.0 < kl < 0.5 * cfg.desired_kl:
                    self._set_learning_rate(min(_MAX_LR, self.learning_rate * 1.5))
            self.optimizer.zero_grad(set_to_none=True)
            out["loss"].backward()
            if self.grad_hook is not None:
                self.grad_hook(params)
            for group in (self.actor_critic.actor.parameters(), self.actor_critic.critic.parameters()):
                nn.utils.clip_grad_norm_(group, cfg.max_grad_norm)
            self.optimizer.step()
            sums += torch.stack([out[k].detach() for k in keys])
            step_rates.append(self.learning_rate)
        stats = dict(zip(keys, (sums / len(step_rates)).tolist()))
        stats["explained_variance"] = float(explained_variance)
        stats["learning_rate"] = self.learning_rate
        stats["learning_rate_mean"], stats["learning_rate_max"] = sum(step_rates) / len(step_rates), max(step_rates)
        return stats

    def state_dict(self) -> dict:
        """Model, normaliser and optimiser state plus the current learning rate (loads with weights_only=True)."""
        return {"actor_critic": self.actor_critic.state_dict(),
                "normalizer": None if self.normalizer is None else self.normalizer.state_dict(),
                "optimizer": self.optimizer.state_dict(), "learning_rate": self.learning_rate}

    def load_state_dict(self, state: dict) -> None:
        """Restore what ``state_dict`` returned."""
        self.actor_critic.load_state_dict(state["actor_critic"])
        if self.normalizer is not None:
            if state.get("normalizer") is None:
                raise ValueError("checkpoint has no observation normaliser but this PPO uses one")
            self.normalizer.load_state_dict(state["normalizer"])
        self.optimizer.load_state_dict(state["optimizer"])
        self._set_learning_rate(float(state["learning_rate"]))
