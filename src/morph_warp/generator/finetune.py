"""Stage 2 of the Morph method: fine-tune the generator on refined motions paired with their conditions.

The built-in generator is fine-tuned with the objective it was pretrained with, MDM's denoising
MSE (``generator.model``), on (motion, condition) pairs: each selected motion keeps the condition
its unrefined original was generated for (``Motion.condition``; ``refine`` carries it through).
Adam at the paper's learning rate 1e-5 by default, for whole epochs over the pairs.

External generators (MDM, MoMask, T2M-GPT, EDGE, ...) are fine-tuned by their own training
scripts: ``morph-warp refine ... --humanml3d DIR`` (and every round of ``morph-warp loop``) writes the
selected motions with their texts in HumanML3D's folder layout (``DIR/new_joints/NAME.npy`` (T, 22,
3) Y-up metres at 20 fps, ``DIR/texts/NAME.txt``, ``DIR/all.txt``), which those scripts read; the
loop's ``--finetune-cmd`` runs such a script each round (``generator.external``).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

from morph_warp.errors import InputError


@dataclass
class FinetuneConfig:
    """Fine-tuning of the built-in generator on (motion, condition) pairs."""

    learning_rate: float = 1e-5
    """Adam learning rate (the Morph paper's 1e-5)"""
    epochs: int = 50
    """passes over the fine-tuning pairs"""
    batch_size: int = 32
    """pairs per optimiser step (at most the number of pairs)"""
    seed: int = 0
    """seed of the minibatch order, diffusion steps and noise"""


def check(cfg: FinetuneConfig, prefix: str = "--") -> None:
    """InputError naming the flag (``prefix`` + field) of the first unusable setting."""
    if not (math.isfinite(cfg.learning_rate) and cfg.learning_rate > 0):
        raise InputError(f"{prefix}learning-rate", f"must be > 0, got {cfg.learning_rate}")
    if cfg.epochs < 0:
        raise InputError(f"{prefix}epochs", f"must be >= 0, got {cfg.epochs}")
    if cfg.batch_size < 1:
        raise InputError(f"{prefix}batch-size", f"must be >= 1, got {cfg.batch_size}")
    if cfg.seed < 0:
        raise InputError(f"{prefix}seed", f"must be >= 0, got {cfg.seed}")


def finetune(generator, motions, cfg: FinetuneConfig, log=print, show_progress: bool = True) -> dict:
    """Fine-tune a ``BuiltinGenerator`` in place on Motions paired with their ``condition``.

    Each motion is brought to the generator's window (``builtin.motion_window``: resampled to its
    fps, first F frames, a short clip holding its last frame).

    Returns:
        The record appended to ``generator.history``: ``stage`` ("finetune"), ``config``, ``clips``,
        ``empty_conditions`` (pairs without a condition), ``steps``, ``mse_before``/``mse_after``
        (denoising MSE on the pairs with fixed draws, ``training.denoising_mse``), ``losses``, ``seconds``.

    Raises:
        InputError: no motions.
    """
    from morph_warp.generator.training import denoising_mse, fit

    motions = list(motions)
    if not motions:
        raise InputError(None, "no motions to fine-tune on")
    start = time.perf_counter()
    x0, tokens = generator.training_data(motions)
    before = denoising_mse(generator, x0, tokens, seed=cfg.seed)
    per_epoch = math.ceil(len(motions) / min(cfg.batch_size, len(motions)))
    steps = cfg.epochs * per_epoch
    history = []
    if steps > 0:
        history = fit(generator, x0, tokens, steps, cfg.batch_size, cfg.learning_rate, seed=cfg.seed,
                      log_every=per_epoch, desc="fine-tuning", show_progress=show_progress)
    after = denoising_mse(generator, x0, tokens, seed=cfg.seed)
    record = {"stage": "finetune", "config": dataclasses.asdict(cfg), "clips": len(motions),
              "empty_conditions": sum(1 for m in motions if not m.condition), "steps": steps,
              "mse_before": before, "mse_after": after, "losses": history, "seconds": time.perf_counter() - start}
    generator.history.append(record)
    log(f"fine-tuned on {len(motions)} clips: {steps} steps at lr {cfg.learning_rate:g}, "
        f"denoising MSE {before:.5f} -> {after:.5f}")
    return record
