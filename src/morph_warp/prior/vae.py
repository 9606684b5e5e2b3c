"""Motion VAE: a variational autoencoder of consecutive-step pose-feature differences.

Its input is one step's difference of pose features ``D s = s_{l+1} - s_l`` (``morph_warp.sim.features``:
per body a 6-D orientation and a root-relative position, in the root's heading frame; orientation
values are unitless matrix entries, positions metres), so one row of input is a (D,) float32 vector
of per-step changes. Inputs are standardised with the mean and standard deviation of the training
deltas (buffers, saved with the weights); the encoder and decoder work in those normalised units.
"""

from __future__ import annotations

import torch
from torch import nn


def _mlp(sizes: list[int]) -> nn.Sequential:
    """Linear layers of ``sizes`` with ELU between them (none after the last)."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ELU())
    return nn.Sequential(*layers)


class MotionVAE(nn.Module):
    """Gaussian VAE over (N, input_dim) feature deltas.

    Args:
        input_dim: D, features per delta (``B * 9`` for B bodies).
        latent_dim: size of the latent code z.
        hidden: encoder hidden widths; the decoder uses them reversed.
        min_std: floor of the normalisation standard deviation, in the features' units (unitless
            rotation entries / metres per step); features that never change in the training data
            (e.g. the root's position relative to itself) would otherwise divide by zero.

    Buffers:
        mean: (D,) float32 mean of the training deltas (raw units).
        std: (D,) float32 standard deviation of the training deltas, floored at ``min_std``.
    """

    def __init__(self, input_dim: int, latent_dim: int = 32, hidden: tuple[int, ...] = (512, 256), min_std: float = 1e-3):
        super().__init__()
        if input_dim < 1 or latent_dim < 1 or not hidden or min(hidden) < 1:
            raise ValueError(f"bad MotionVAE sizes: input_dim={input_dim}, latent_dim={latent_dim}, hidden={hidden}")
        self.input_dim, self.latent_dim, self.hidden, self.min_std = int(input_dim), int(latent_dim), tuple(int(h) for h in hidden), float(min_std)
        self.encoder = _mlp([self.input_dim, *self.hidden, 2 * self.latent_dim])
        self.decoder = _mlp([self.latent_dim, *reversed(self.hidden), self.input_dim])
        self.register_buffer("mean", torch.zeros(self.input_dim))
        self.register_buffer("std", torch.ones(self.input_dim))

    @classmethod
    def from_state_dict(cls, state: dict[str, torch.Tensor]) -> "MotionVAE":
        """A MotionVAE with the sizes read off ``state`` (a ``state_dict()``), loaded with it."""
        enc = sorted(int(k.split(".")[1]) for k in state if k.startswith("encoder.") and k.endswith(".weight"))
        widths = [state[f"encoder.{i}.weight"].shape[0] for i in enc]
        vae = cls(int(state["mean"].shape[0]), latent_dim=widths[-1] // 2, hidden=tuple(widths[:-1]))
        vae.load_state_dict(state)
        return vae

    @torch.no_grad()
    def set_normalization(self, deltas: torch.Tensor) -> None:
        """Set ``mean``/``std`` from training deltas (M, D) in raw units (M >= 1)."""
        if deltas.ndim != 2 or deltas.shape[1] != self.input_dim or deltas.shape[0] < 1:
            raise ValueError(f"deltas must be (M >= 1, {self.input_dim}), got {tuple(deltas.shape)}")
        d = deltas.to(self.mean.device, torch.float32)
        self.mean.copy_(d.mean(0))
        self.std.copy_(d.std(0, correction=0).clamp_min(self.min_std))

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        """(N, D) raw deltas -> (N, D) normalised units."""
        return (x - self.mean) / self.std

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(N, D) raw deltas -> (mu, logvar), each (N, latent_dim), of the Gaussian posterior q(z|x)."""
        mu, logvar = self.encoder(self.normalize(x)).chunk(2, dim=-1)
        return mu, logvar

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """(N, latent_dim) codes -> (N, D) reconstruction in normalised units."""
        return self.decoder(z)

    def _forward_normalized(self, x: torch.Tensor, sample: bool) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        mu, logvar = self.encode(x)
        z = mu + torch.randn_like(mu) * torch.exp(0.5 * logvar) if sample else mu
        return self.decode(z), mu, logvar

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Reconstruct (N, D) raw deltas.

        In training mode z is sampled from q(z|x) (reparameterisation); in eval mode z = mu.

        Returns:
            recon: (N, D) reconstruction in raw units (de-normalised, comparable with ``x``).
            mu, logvar: (N, latent_dim) posterior mean and log-variance.
        """
        recon, mu, logvar = self._forward_normalized(x, sample=self.training)
        return recon * self.std + self.mean, mu, logvar

    def elbo_loss(self, x: torch.Tensor, beta: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Negative ELBO of (N, D) raw deltas (scalars; lower is better).

        recon_loss = mean over samples and dims of the squared error in normalised units (a
        unit-variance Gaussian likelihood, up to constants and a 1/(2D) scale);
        kl = mean over samples of KL(q(z|x) || N(0, I)) summed over latent dims;
        loss = recon_loss + beta * kl. z is sampled in training mode and is mu in eval mode.

        Returns:
            (loss, recon_loss, kl), each a 0-d tensor.
        """
        recon, mu, logvar = self._forward_normalized(x, sample=self.training)
        recon_loss = (recon - self.normalize(x)).pow(2).mean()
        kl = (-0.5 * (1.0 + logvar - mu.pow(2) - logvar.exp()).sum(-1)).mean()
        return recon_loss + beta * kl, recon_loss, kl

    def reconstruction_error(self, x: torch.Tensor) -> torch.Tensor:
        """(N,) mean over the D dims of |recon - x| in normalised units, decoding z = mu (deterministic in any mode)."""
        recon, _, _ = self._forward_normalized(x, sample=False)
        return (recon - self.normalize(x)).abs().mean(-1)
