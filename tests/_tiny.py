"""The tiny trained checkpoint several test modules refine with: one PPO iteration of 4 worlds on the bundled
MDM sample (see the ``tiny_checkpoint`` fixture in conftest.py, which trains it once per session)."""

from pathlib import Path

from morph_warp.assets import asset_path

from _cli import run_cli

SAMPLE = str(asset_path("samples/run_in_circle_results.npy"))
TINY_TRAIN = ["--worlds", "4", "--ppo.steps-per-env", "8", "--ppo.minibatches", "2", "--ppo.epochs", "2",
              "--ppo.actor-hidden", "64", "64", "--ppo.critic-hidden", "64", "64",
              "--vae.epochs", "1", "--vae.min-steps", "0", "--vae.hidden", "32", "--vae.latent-dim", "8"]


def train_tiny_checkpoint(out: Path) -> Path:
    """Train the tiny run into ``out`` and return its ``checkpoint.pt``."""
    code, stdout, stderr = run_cli("train", "--motions", SAMPLE, "--out", str(out), "--iterations", "1", *TINY_TRAIN)
    assert code == 0, stdout + stderr
    return Path(out) / "checkpoint.pt"
