"""Pretraining the built-in generator on the procedural source, artifacts included.

The set: ``clips`` procedural clips (``morph_warp.motion.procedural.dataset.make_clip``: clip i of
seed s is the clip ``morph-warp generate --seed s --seconds F/fps --fps fps`` writes), each with a
random mix of generator-like artifacts (float, sink, drift, skate, lean, jitter, root jumps, bone
drift, fps mismatch; 20 % of the clips clean by default), so the trained model's samples carry
the same kinds of artifacts. The last ``holdout`` clips are not trained on; the denoising MSE on
them (fixed draws, ``training.denoising_mse``) is reported before and after.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

from morph_warp.devices import check_torch_device
from morph_warp.errors import InputError
from morph_warp.generator.model import ModelConfig


@dataclass
class PretrainConfig:
    """Pretraining of the built-in generator."""

    out: str = field(metadata={"metavar": "FILE.pt"})
    """where the pretrained generator is written (atomically)"""
    clips: int = 2000
    """procedural clips in the pretraining set (the last --holdout of them are held out)"""
    holdout: int = 64
    """clips held out of training for the reported denoising MSE"""
    seed: int = 0
    """seed of the procedural set, the network initialisation and the minibatches"""
    artifacts: str = "random"
    """artifacts of the pretraining clips: random (a random mix per clip, as morph-warp generate --artifacts random) or none"""
    clean_share: float = 0.2
    """with random artifacts, the share of clips left clean"""
    steps: int = 2000
    """optimiser steps"""
    batch_size: int = 64
    """clips per step"""
    learning_rate: float = 2e-4
    """Adam learning rate (linear warm-up over the first 5 % of the steps, cosine decay to 10 %)"""
    device: str = "cpu"
    """torch device: cpu, cuda, cuda:N"""
    model: ModelConfig = field(default_factory=ModelConfig)


def check(cfg: PretrainConfig) -> None:
    """InputError naming the flag of the first unusable setting."""
    if cfg.clips < 2:
        raise InputError("--clips", f"must be >= 2, got {cfg.clips}")
    if not 1 <= cfg.holdout < cfg.clips:
        raise InputError("--holdout", f"must be between 1 and --clips - 1, got {cfg.holdout}")
    if cfg.artifacts not in ("random", "none"):
        raise InputError("--artifacts", f"expected random or none, got {cfg.artifacts!r}")
    if not 0.0 <= cfg.clean_share <= 1.0:
        raise InputError("--clean-share", f"must be in [0, 1], got {cfg.clean_share}")
    for name in ("steps", "batch_size"):
        if getattr(cfg, name) < 1:
            raise InputError("--" + name.replace("_", "-"), f"must be >= 1, got {getattr(cfg, name)}")
    if cfg.seed < 0:
        raise InputError("--seed", f"must be >= 0, got {cfg.seed}")
    if not (math.isfinite(cfg.learning_rate) and cfg.learning_rate > 0):
        raise InputError("--learning-rate", f"must be > 0, got {cfg.learning_rate}")
    try:
        cfg.model.check()
    except ValueError as err:
        raise InputError("--model", str(err)) from None
    check_torch_device(cfg.device)
    if Path(cfg.out).is_dir():
        raise InputError(cfg.out, "is a directory; give the generator file to write (.pt)")


def pretraining_set(cfg: PretrainConfig, progress=None) -> list:
    """The procedural clips of the pretraining set (module docstring), in index order."""
    from morph_warp.motion.procedural import MIN_SECONDS
    from morph_warp.motion.procedural.dataset import SetConfig, make_clip

    seconds = max(MIN_SECONDS, cfg.model.frames / cfg.model.fps)
    set_cfg = SetConfig(out=Path(cfg.out).parent, count=cfg.clips, seed=cfg.seed, seconds=seconds, fps=cfg.model.fps,
                        artifacts="random" if cfg.artifacts == "random" else {}, clean_share=cfg.clean_share)
    clips = []
    for i in range(cfg.clips):
        clips.append(make_clip(set_cfg, i)[0])
        if progress is not None:
            progress(1)
    return clips


def pretrain(cfg: PretrainConfig, log=print, show_progress: bool = True):
    """Build the set, train a new generator on it, write it to ``cfg.out``.

    Returns:
        (the ``BuiltinGenerator``, its pretraining record: settings, losses, held-out MSE before and
        after, seconds) - the record is also appended to the generator's ``history``.
    """
    import sys

    from tqdm import tqdm

    from morph_warp.generator.builtin import BuiltinGenerator
    from morph_warp.generator.training import denoising_mse, fit

    check(cfg)
    start = time.perf_counter()
    with tqdm(total=cfg.clips, desc="procedural clips", unit="clip", file=sys.stderr, leave=False,
              disable=not show_progress) as bar:
        clips = pretraining_set(cfg, progress=bar.update)
    train_clips, held = clips[: cfg.clips - cfg.holdout], clips[cfg.clips - cfg.holdout:]
    made = time.perf_counter()
    log(f"pretraining set: {len(train_clips)} procedural clips (+{len(held)} held out), artifacts {cfg.artifacts}, "
        f"{made - start:.1f} s")
    gen = BuiltinGenerator.from_motions(train_clips, cfg.model, seed=cfg.seed, device=cfg.device)
    x0, tokens = gen.training_data(train_clips)
    hx, htok = gen.training_data(held)
    before = denoising_mse(gen, hx, htok, seed=cfg.seed)
    log(f"generator: {gen.parameter_count:,} parameters ({4 * gen.parameter_count / 1e6:.2f} MB float32); "
        f"held-out denoising MSE {before:.4f} before training")
    history = fit(gen, x0, tokens, cfg.steps, cfg.batch_size, cfg.learning_rate, seed=cfg.seed,
                  warmup_steps=max(1, cfg.steps // 20), decay=True, log_every=max(1, cfg.steps // 20),
                  desc="pretraining", show_progress=show_progress)
    after = denoising_mse(gen, hx, htok, seed=cfg.seed)
    seconds = time.perf_counter() - start
    record = {"stage": "pretrain", "config": dataclasses.asdict(cfg), "clips": len(train_clips), "holdout": len(held),
              "heldout_mse_before": before, "heldout_mse_after": after, "train_loss_first": history[0]["loss"],
              "train_loss_last": history[-1]["loss"], "losses": history, "seconds": seconds}
    gen.history.append(record)
    gen.save(cfg.out)
    log(f"held-out denoising MSE {before:.4f} -> {after:.4f}; wrote {cfg.out} ({seconds:.0f} s)")
    return gen, record
