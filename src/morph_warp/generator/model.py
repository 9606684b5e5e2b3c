"""The built-in generator's network and diffusion process (torch).

A denoising diffusion model in the style of MDM (Tevet et al. 2023), small enough for a CPU:

- data x0: (B, F, D) normalised motion features (``generator.features``: D = 67 per frame, F
  frames at the generator's fps), normalised per column by the pretraining set's mean and std;
- forward process: x_t = sqrt(abar_t) x0 + sqrt(1 - abar_t) eps, t = 0..S-1, with the cosine
  schedule of Nichol & Dhariwal (2021) for abar;
- the network predicts x0 from (x_t, t, text) (MDM's parameterisation), and the training loss is
  MDM's simple objective, the mean squared error ||x0 - G(x_t, t, c)||^2 over frames and features;
  the same loss fine-tunes the model on refined motions (the Morph paper's stage 2);
- sampling: deterministic DDIM (eta = 0) over ``sample_steps`` evenly spaced steps from pure noise
  drawn with a seeded generator, so a seed gives the same samples.

Network: the hashed text tokens (``generator.text``) are mean-pooled by an ``EmbeddingBag``, the
diffusion step gets a sinusoidal embedding and an MLP; their sum is prepended as one token and
also added to every frame token (linear projection of x_t plus a sinusoidal frame position); a
pre-norm transformer encoder runs over the F + 1 tokens and a linear head gives x0 for each frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from morph_warp.generator.features import FEATURE_DIM


@dataclass
class ModelConfig:
    """Shape of the built-in generator (fixed when it is created; stored in its file)."""

    frames: int = 80
    """frames of every generated clip"""
    fps: float = 20.0
    """frame rate of the generated clips (HumanML3D's 20 by default), frames per second"""
    width: int = 96
    """transformer width (token size)"""
    layers: int = 3
    """transformer encoder layers"""
    heads: int = 4
    """attention heads"""
    ff: int = 192
    """hidden size of each layer's feed-forward block"""
    text_buckets: int = 512
    """hash buckets of the text tokens (words and word pairs)"""
    diffusion_steps: int = 100
    """S, steps of the forward diffusion process"""
    sample_steps: int = 50
    """DDIM steps when sampling (at most S)"""

    def check(self) -> None:
        for name in ("frames", "width", "layers", "heads", "ff", "text_buckets", "diffusion_steps", "sample_steps"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.frames < 4:
            raise ValueError(f"frames must be >= 4 (the metrics need 4), got {self.frames}")
        if self.width % self.heads:
            raise ValueError(f"width ({self.width}) must be a multiple of heads ({self.heads})")
        if self.sample_steps > self.diffusion_steps:
            raise ValueError(f"sample_steps ({self.sample_steps}) must be <= diffusion_steps ({self.diffusion_steps})")
        if not (math.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"fps must be > 0, got {self.fps}")


def sinusoid(positions: torch.Tensor, width: int) -> torch.Tensor:
    """(N, width) sinusoidal embedding of (N,) positions (Vaswani et al.)."""
    half = width // 2
    freq = torch.exp(-math.log(10000.0) * torch.arange(half, device=positions.device, dtype=torch.float32) / max(half, 1))
    angle = positions.float()[:, None] * freq[None]
    out = torch.cat([torch.sin(angle), torch.cos(angle)], dim=1)
    return nn.functional.pad(out, (0, width - 2 * half))


def cosine_alpha_bar(steps: int) -> torch.Tensor:
    """(S,) float64 abar_t of the cosine schedule, t = 0..S-1 (abar_0 close to 1, abar_{S-1} close to 0)."""
    s = 0.008
    t = torch.arange(steps + 1, dtype=torch.float64) / steps
    f = torch.cos((t + s) / (1 + s) * math.pi / 2) ** 2
    betas = torch.clamp(1 - f[1:] / f[:-1], max=0.999)
    return torch.cumprod(1 - betas, dim=0)


class Denoiser(nn.Module):
    """x0 prediction G(x_t, t, text): (B, F, D) noisy normalised features, (B,) int steps and (B, L)
    token ids (0 = padding) -> (B, F, D) predicted clean normalised features."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        w = int(cfg.width)
        self.width = w
        self.inp = nn.Linear(FEATURE_DIM, w)
        self.text = nn.EmbeddingBag(int(cfg.text_buckets) + 1, w, mode="mean", padding_idx=0)
        self.time = nn.Sequential(nn.Linear(w, w), nn.SiLU(), nn.Linear(w, w))
        layer = nn.TransformerEncoderLayer(w, int(cfg.heads), int(cfg.ff), dropout=0.0, activation="gelu",
                                           batch_first=True, norm_first=True)
        self.encoder = nn.TransformerEncoder(layer, int(cfg.layers), enable_nested_tensor=False)
        self.norm = nn.LayerNorm(w)
        self.out = nn.Linear(w, FEATURE_DIM)
        self.register_buffer("position", sinusoid(torch.arange(int(cfg.frames)), w), persistent=False)

    def forward(self, x_t: torch.Tensor, t: torch.Tensor, tokens: torch.Tensor) -> torch.Tensor:
        cond = self.time(sinusoid(t, self.width)) + self.text(tokens)
        h = self.inp(x_t) + self.position[: x_t.shape[1]] + cond[:, None]
        h = self.encoder(torch.cat([cond[:, None], h], dim=1))[:, 1:]
        return self.out(self.norm(h))


class Diffusion:
    """The forward process and the DDIM sampler around a :class:`Denoiser` (module docstring)."""

    def __init__(self, steps: int):
        self.steps = int(steps)
        self.alpha_bar = cosine_alpha_bar(self.steps).float()

    def noised(self, x0: torch.Tensor, t: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """x_t (B, F, D) of clean x0 (B, F, D) at steps t (B,) with noise eps (B, F, D)."""
        ab = self.alpha_bar.to(x0.device)[t][:, None, None]
        return ab.sqrt() * x0 + (1 - ab).sqrt() * noise

    def loss(self, model: Denoiser, x0: torch.Tensor, tokens: torch.Tensor, t: torch.Tensor, noise: torch.Tensor):
        """Per-sample MSE (B,) of the x0 prediction: mean over frames and features of (G(x_t, t, c) - x0)^2."""
        pred = model(self.noised(x0, t, noise), t, tokens)
        return ((pred - x0) ** 2).mean(dim=(1, 2))

    @torch.no_grad()
    def sample(self, model: Denoiser, tokens: torch.Tensor, frames: int, sample_steps: int, noise: torch.Tensor,
               clamp: float = 8.0) -> torch.Tensor:
        """DDIM (eta = 0) samples (B, F, D) normalised features from initial noise (B, F, D).

        ``clamp`` bounds each predicted x0 (in normalised units) so that an early, poor prediction
        cannot blow up the following steps.
        """
        ab = self.alpha_bar.to(noise.device)
        schedule = torch.linspace(self.steps - 1, 0, int(sample_steps)).round().long().tolist()
        x = noise
        x0 = noise
        for i, t in enumerate(schedule):
            tt = torch.full((x.shape[0],), t, dtype=torch.long, device=x.device)
            x0 = model(x, tt, tokens).clamp(-clamp, clamp)
            if i + 1 == len(schedule):
                break
            a_t, a_prev = ab[t], ab[schedule[i + 1]]
            eps = (x - a_t.sqrt() * x0) / (1 - a_t).sqrt()
            x = a_prev.sqrt() * x0 + (1 - a_prev).sqrt() * eps
        return x0
