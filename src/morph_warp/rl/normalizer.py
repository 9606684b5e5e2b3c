"""Running mean/variance observation normaliser."""

from __future__ import annotations

import torch
from torch import nn


class RunningNormalizer(nn.Module):
    """Normalises (N, dim) inputs by the mean and variance of every sample passed to ``update``.

    Buffers (float64, on the module's device): ``mean`` (dim,), ``var`` (dim,) the population
    variance (numpy's ``var`` with ddof=0), ``count`` () the number of samples seen. Before the first
    update the normaliser is the identity (mean 0, var 1). ``forward`` returns
    clamp((x - mean) / sqrt(var + eps), -clip, clip) in x's dtype; the default eps = 1e-4 floors the
    scale at 0.01 input units, so features that barely vary (float noise) are not blown up to +-clip.
    """

    def __init__(self, dim: int, clip: float = 5.0, eps: float = 1e-4):
        super().__init__()
        self.dim, self.clip, self.eps = int(dim), float(clip), float(eps)
        self.register_buffer("mean", torch.zeros(self.dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(self.dim, dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Fold the samples ``x`` (N, dim) into the statistics (parallel mean/variance combination)."""
        if x.ndim != 2 or x.shape[1] != self.dim:
            raise ValueError(f"expected (N, {self.dim}) samples, got {tuple(x.shape)}")
        n = x.shape[0]
        if n == 0:
            return
        x = x.to(self.mean.device, torch.float64)
        batch_mean = x.mean(0)
        batch_var = x.var(0, unbiased=False)
        total = self.count + n
        # difference of the two means
        delta = batch_mean - self.mean
        # combined mean: old mean moved towards the batch mean by the batch's share of samples
        self.mean += delta * (n / total)
        # combined sum of squared deviations: both parts plus the between-means term
        m2 = self.var * self.count + batch_var * n + delta.square() * (self.count * n / total)
        self.var.copy_(m2 / total)
        self.count.copy_(total)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalised ``x`` (N, dim), same dtype and device as ``x``."""
        mean = self.mean.to(x.dtype)
        std = torch.sqrt(self.var + self.eps).to(x.dtype)
        return ((x - mean) / std).clamp(-self.clip, self.clip)
