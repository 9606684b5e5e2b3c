"""Training the Motion VAE on the reference motions' feature deltas (before imitation training)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import torch

from morph_warp.prior.vae import MotionVAE


@dataclass
class VAEConfig:
    """Motion VAE prior training settings."""

    epochs: int = 20
    """passes over the reference feature deltas (each pass is ceil(M / batch_size) Adam steps)"""
    batch_size: int = 1024
    """deltas per Adam step (the whole set when it is smaller)"""
    learning_rate: float = 1e-3
    """Adam learning rate of the VAE"""
    beta: float = 1e-3
    """weight of the KL term of the ELBO (loss = reconstruction MSE in normalised units + beta * KL)"""
    latent_dim: int = 32
    """size of the VAE's latent code"""
    hidden: tuple[int, ...] = (512, 256)
    """encoder hidden layer widths (the decoder uses them reversed)"""
    min_steps: int = 1000
    """at least this many Adam steps in all: a small set of deltas gets more epochs (0: exactly ``epochs``)"""


def train_vae(deltas, cfg: VAEConfig, device="cpu", seed: int = 0) -> tuple[MotionVAE, list[dict]]:
    """Fit a MotionVAE to feature deltas by minimising the negative ELBO with Adam.

    Args:
        deltas: (M, D) float array (torch tensor or numpy) of consecutive-frame pose-feature differences
            in raw units (``morph_warp.sim.features.reference_feature_deltas``), M >= 1, finite.
        cfg: training settings; ``epochs=0`` returns the initialised, normalised, untrained model.
        device: torch device for the model and the training.
        seed: seeds the weight initialisation, the minibatch order and the latent samples (the same
            seed gives the same initial weights whatever ``epochs`` is).

    Returns:
        (vae, history): the trained model on ``device`` in eval mode (its parameters still require
        grad; ``PriorReward`` freezes it), and one dict per epoch with ``epoch`` (1-based), ``steps``
        (Adam steps so far), ``loss``, ``recon_loss``, ``kl`` (sample-weighted means over the epoch's
        minibatches, training mode) and ``seconds`` (wall time of the epoch).
    """
    x = torch.as_tensor(np.asarray(deltas, np.float32) if not torch.is_tensor(deltas) else deltas, dtype=torch.float32)
    if x.ndim != 2 or x.shape[0] < 1 or x.shape[1] < 1:
        raise ValueError(f"deltas must be (M >= 1, D >= 1), got {tuple(x.shape)}")
    if not torch.isfinite(x).all():
        raise ValueError("deltas contain NaN or Inf")
    if cfg.epochs < 0 or cfg.min_steps < 0 or cfg.batch_size < 1 or cfg.learning_rate <= 0 or cfg.beta < 0:
        raise ValueError(f"bad VAEConfig: {cfg}")
    device = torch.device(device)
    x = x.to(device)
    gen = torch.Generator(device="cpu").manual_seed(seed)
    cuda_ids = [device.index if device.index is not None else torch.cuda.current_device()] if device.type == "cuda" else []
    # seed locally: the caller's global RNG streams are left as they were
    with torch.random.fork_rng(devices=cuda_ids):
        torch.manual_seed(seed)
        vae = MotionVAE(x.shape[1], cfg.latent_dim, tuple(cfg.hidden)).to(device)
        vae.set_normalization(x)
        opt = torch.optim.Adam(vae.parameters(), lr=cfg.learning_rate)
        history: list[dict] = []
        m, bs = x.shape[0], min(cfg.batch_size, x.shape[0])
        steps = 0
        vae.train()
        per_epoch = math.ceil(m / bs)
        epochs = max(cfg.epochs, math.ceil(cfg.min_steps / per_epoch)) if cfg.epochs > 0 else 0
        for epoch in range(1, epochs + 1):
            start = time.perf_counter()
            order = torch.randperm(m, generator=gen).to(device)
            sums = {"loss": 0.0, "recon_loss": 0.0, "kl": 0.0}
            for b in range(math.ceil(m / bs)):
                batch = x[order[b * bs : (b + 1) * bs]]
                loss, recon, kl = vae.elbo_loss(batch, cfg.beta)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                steps += 1
                for k, v in (("loss", loss), ("recon_loss", recon), ("kl", kl)):
                    sums[k] += float(v.detach()) * batch.shape[0]
            history.append({"epoch": epoch, "steps": steps, **{k: v / m for k, v in sums.items()},
                            "seconds": time.perf_counter() - start})
    vae.eval()
    return vae, history
