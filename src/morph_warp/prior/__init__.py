"""Motion VAE prior (torch only): a VAE trained on the reference motions' consecutive-step pose-feature
differences before imitation training, then frozen; it supplies the prior reward
1 - sigmoid(reconstruction error) of every simulated step.

- :mod:`morph_warp.prior.vae` — ``MotionVAE`` (input normalisation, encoder/decoder, ELBO, error).
- :mod:`morph_warp.prior.train` — ``VAEConfig``, ``train_vae``.
- :mod:`morph_warp.prior.reward` — ``PriorReward``, an ``extra_rewards`` function for the PPO runner.
"""

from morph_warp.prior.reward import PriorReward
from morph_warp.prior.train import VAEConfig, train_vae
from morph_warp.prior.vae import MotionVAE

__all__ = ["MotionVAE", "PriorReward", "VAEConfig", "train_vae"]
