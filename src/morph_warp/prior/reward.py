"""The prior reward: how much a simulated step's pose change looks like the reference motions'."""

from __future__ import annotations

import torch

from morph_warp.prior.vae import MotionVAE


class PriorReward:
    """r_prior = 1 - sigmoid(err) per world, with err the frozen Motion VAE's reconstruction error of
    the step's pose-feature difference ``obs_after[:, feature_slice] - obs_before[:, feature_slice]``.

    The paper writes err = ||D s_bar - D s||_1; here err is the *mean* absolute error over the
    normalised feature dims (``MotionVAE.reconstruction_error``), so its scale does not depend on
    the number of features (bodies). err >= 0, so the reward lies in (0, 0.5]; 0.5 is a perfect
    reconstruction. Worlds that are done after the step get 0: their ``obs_after`` is the reset
    observation of a new episode, not the next state.

    Fits ``OnPolicyRunner``'s ``extra_rewards`` entries ``(name, weight, fn)``. The VAE is frozen in
    place (eval mode, ``requires_grad_(False)``) and moved to the observations' device on first use.

    Args:
        vae: a trained MotionVAE whose ``input_dim`` equals the slice's width.
        feature_slice: contiguous observation columns of the pose features, non-negative start and an
            explicit stop (``sim.features.pose_feature_slice``).
    """

    def __init__(self, vae: MotionVAE, feature_slice: slice):
        start, stop, step = feature_slice.start or 0, feature_slice.stop, feature_slice.step or 1
        if stop is None or start < 0 or step != 1 or stop - start != vae.input_dim:
            raise ValueError(f"feature slice {feature_slice} must be contiguous with {vae.input_dim} columns (the VAE's input_dim)")
        self.vae = vae.eval().requires_grad_(False)
        self.feature_slice = feature_slice

    @torch.no_grad()
    def __call__(self, obs_before: torch.Tensor, obs_after: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
        """Prior reward of one step.

        Args:
            obs_before: (N, obs_dim) float32 observations before the step (a copy: the env's ``obs``
                is overwritten in place by ``step``).
            obs_after: (N, obs_dim) float32 observations after the step.
            done: (N,) int/bool, non-zero where the episode ended at this step.

        Returns:
            (N,) float32 reward on ``obs_after``'s device, in [0, 0.5].
        """
        if obs_before.shape != obs_after.shape or obs_before.ndim != 2 or done.shape != obs_before.shape[:1]:
            raise ValueError(f"shapes: obs_before {tuple(obs_before.shape)}, obs_after {tuple(obs_after.shape)}, done {tuple(done.shape)}")
        if self.vae.mean.device != obs_after.device:
            self.vae.to(obs_after.device)
        s = self.feature_slice
        delta = (obs_after[:, s] - obs_before[:, s]).float()
        reward = 1.0 - torch.sigmoid(self.vae.reconstruction_error(delta))
        return torch.where(done.to(obs_after.device) != 0, torch.zeros_like(reward), reward)
