"""Gradient steps on the built-in generator's denoising MSE, shared by pretraining and fine-tuning.

The objective is MDM's: for a clip x0 (normalised features) with condition c, a uniformly drawn
diffusion step t and noise eps, (G(x_t, t, c) - x0)^2 averaged over frames and features, minimised
with Adam. :func:`denoising_mse` measures it with steps and noise drawn from a fixed seed, so two
calls on the same data and weights give the same number (how tests and reports compare weights).
"""

from __future__ import annotations

import math
import sys

import torch


def denoising_mse(generator, x0: torch.Tensor, tokens: torch.Tensor, seed: int = 0, repeats: int = 4,
                  batch: int = 256) -> float:
    """Mean denoising MSE of normalised clips x0 (N, F, 67) with tokens (N, L), over ``repeats`` draws of
    (t, eps) per clip from a CPU generator seeded with ``seed`` (deterministic for fixed weights)."""
    rng = torch.Generator().manual_seed(int(seed))
    total, count = 0.0, 0
    model = generator.model
    was_training = model.training
    model.eval()
    with torch.no_grad():
        for _ in range(int(repeats)):
            for start in range(0, x0.shape[0], int(batch)):
                xb, tb = x0[start:start + batch], tokens[start:start + batch]
                total += float(generator.loss(xb, tb, rng).sum())
                count += xb.shape[0]
    model.train(was_training)
    return total / max(count, 1)


def fit(generator, x0: torch.Tensor, tokens: torch.Tensor, steps: int, batch_size: int, learning_rate: float,
        seed: int = 0, warmup_steps: int = 0, decay: bool = False, grad_clip: float = 1.0, log_every: int = 50,
        desc: str = "training", show_progress: bool = True) -> list[dict]:
    """Train ``generator.model`` for ``steps`` Adam steps on minibatches of (x0, tokens).

    Minibatches walk through a fresh permutation of the clips each epoch (all drawn from a CPU
    generator seeded with ``seed``, as are the diffusion steps and noise).

    Args:
        generator: a ``BuiltinGenerator`` (its model is trained in place).
        x0: (N, F, 67) normalised features on the generator's device; tokens: (N, L) their conditions.
        steps: optimiser steps.
        batch_size: clips per step (at most N).
        learning_rate: Adam's rate (after the warm-up; with ``decay``, cosine-decayed to 10 % at the end).
        warmup_steps: linear warm-up from 0.
        grad_clip: clip the gradient norm to this (0 turns it off).
        log_every: a history row (mean loss of the last rows' steps) every this many steps, and at the end.
        show_progress: a tqdm bar on stderr.

    Returns:
        History rows ``{"step", "loss", "lr"}``.
    """
    from tqdm import tqdm

    n = x0.shape[0]
    if n == 0:
        raise ValueError("no clips to train on")
    batch_size = max(1, min(int(batch_size), n))
    rng = torch.Generator().manual_seed(int(seed))
    model = generator.model
    model.train()
    optimiser = torch.optim.Adam(model.parameters(), lr=float(learning_rate))
    history, window = [], []
    order, cursor = torch.randperm(n, generator=rng), 0
    bar = tqdm(range(1, int(steps) + 1), desc=desc, unit="step", file=sys.stderr, leave=False,
               disable=not show_progress or steps < 20)
    for step in bar:
        if cursor + batch_size > n:
            order, cursor = torch.randperm(n, generator=rng), 0
        idx = order[cursor:cursor + batch_size].to(x0.device)
        cursor += batch_size
        lr = float(learning_rate)
        if warmup_steps > 0 and step <= warmup_steps:
            lr *= step / warmup_steps
        elif decay:
            progress = (step - warmup_steps) / max(1, steps - warmup_steps)
            lr *= 0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * progress))
        for group in optimiser.param_groups:
            group["lr"] = lr
        loss = generator.loss(x0[idx], tokens[idx], rng).mean()
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        if grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
        optimiser.step()
        window.append(loss.item())
        if step % max(1, int(log_every)) == 0 or step == steps:
            history.append({"step": step, "loss": sum(window) / len(window), "lr": lr})
            bar.set_postfix(loss=f"{history[-1]['loss']:.4f}")
            window = []
    model.eval()
    return history
