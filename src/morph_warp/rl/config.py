"""PPO settings. Each field's docstring (the string literal under it) becomes its ``--help`` text."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class PPOConfig:
    """Proximal policy optimisation of a Gaussian policy with a fixed diagonal covariance (the paper's)."""

    learning_rate: float = 1e-4
    """Adam learning rate (the paper's: 4e-5); the starting value when desired_kl is set"""
    steps_per_env: int = 16
    """policy steps collected from every world per iteration (rollout length). 16 (was 32): twice the updates a minute
    at a given env step rate. From scratch on the 270 clips of benchmarks/RESULTS.md (16,384 worlds) 16 with
    first_frame_share 0.25 imitated 90.4% of them from frame 0 after 24 minutes (H200) where 32 with share 0 had 84.1%
    after 23 (H100); one seed each"""
    epochs: int = 5
    """passes over each rollout in the update"""
    minibatches: int = 4
    """minibatches per epoch (each holds steps_per_env * worlds / minibatches samples)"""
    gamma: float = 0.99
    """discount factor per policy step"""
    lam: float = 0.95
    """GAE lambda (bias/variance trade-off of the advantage estimate)"""
    clip: float = 0.2
    """PPO ratio clip epsilon of the surrogate objective"""
    value_coef: float = 1.0
    """weight of the value (critic) loss"""
    max_grad_norm: float = 1.0
    """gradient norm clip of each optimiser step, applied to the actor and the critic separately (the critic's
    gradient, large while the value targets are far off, must not scale the actor's step down)"""
    actor_hidden: tuple[int, ...] = (1024, 512)
    """hidden layer widths of the actor MLP (ELU activations)"""
    critic_hidden: tuple[int, ...] = (1024, 512)
    """hidden layer widths of the critic MLP (ELU activations)"""
    action_std: float = 0.1
    """fixed standard deviation of every action dimension (the paper's fixed diagonal Sigma; the paper's value is 0.05),
    action units. With 0.05 the first update's KL cut the adaptive lr to 1e-6 and episodes did not grow (H100, 2.3 min)"""
    desired_kl: float | None = 0.1
    """when set, adapt the learning rate each minibatch to keep the policy KL near this value (None: fixed lr).
    0.1 (was 0.03): the bundled policy's runs and every from-scratch GPU run since 2026-12-21 used it; on one CPU walk
    (64 worlds) it ended with the longest episodes of 0.03, 0.1, 0.3 and 1.0 and held the most of the walk from frame 0.
    With the fixed std 0.05 on 69 actions a fixed lr 4e-5 moved the policy by 8-12 nats per update (clip fraction 0.9)
    in a 4-world CPU smoke run, so the rate adapts (rsl_rl's rule). Side by side on the shared clips (H100, 2,048
    worlds, 4 min): 0.01 held the lr near 2e-6 and 0.03 near 2e-5, with faster growth of episode length (21.8 vs 23.6
    steps at iteration 180) and no instability in 266 iterations. Those are rates after the update: within an update the
    rate climbs from there and falls back (on a CPU walk at 0.03 the steps' mean was 9x the logged rate)"""
    normalize_obs: bool = True
    """normalise observations with running mean and variance (clipped to +-5 standard deviations)"""
    bf16: bool = False
    """on CUDA, run the actor's and critic's layers in bfloat16 (torch.autocast) wherever the networks run: collection,
    update, evaluation and refine on a GPU. Their outputs, the losses and Adam stay float32, so the stored and the
    recomputed log-probabilities of one rollout agree; on CPU the networks stay float32. Off: float32 (with TF32
    matrix products where train's tf32 is on). For the PPO update's time (15% of an H200 iteration,
    benchmarks/RESULTS.md). On an H100 at 16,384 worlds it cut the update 0.41 -> 0.33 s an iteration, 201k -> 207k env
    steps/s (benchmarks/train_breakdown.py); its effect on learning is not measured"""

    def __post_init__(self):
        for name in ("steps_per_env", "epochs", "minibatches"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        if not self.action_std > 0:
            raise ValueError(f"action_std must be positive, got {self.action_std}")
        if self.desired_kl is not None and not self.desired_kl > 0:
            raise ValueError(f"desired_kl must be positive or None, got {self.desired_kl}")
        self.actor_hidden = tuple(int(h) for h in self.actor_hidden)
        self.critic_hidden = tuple(int(h) for h in self.critic_hidden)
