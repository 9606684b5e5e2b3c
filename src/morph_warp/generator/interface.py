"""What the pipeline asks of a motion generator (built-in or external).

A generator samples one motion per condition; a fine-tunable one also learns from (motion,
condition) pairs and saves its weights. The Morph loop (``pipeline.loop``) needs nothing else.
Motions follow morph-warp's conventions (``morph_warp.motion.motion.Motion``: joints (T, J, 3)
world Z-up metres, floor z = 0, ``fps``, ``condition`` the prompt it was generated for).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable


@runtime_checkable
class Generator(Protocol):
    """Sampling interface: ``name``, ``fine_tunable`` and ``sample``.

    ``sample(conditions, seed=0, name_prefix="gen_", progress=None)`` returns one Motion per
    condition, in order, with ``condition`` set to it and ``name`` ``<name_prefix><i:06d>``;
    ``progress(count)``, when given, is told how many more are done.
    """

    name: str
    fine_tunable: bool

    def sample(self, conditions, seed: int = 0, name_prefix: str = "gen_", progress=None) -> list: ...


@runtime_checkable
class FineTunable(Generator, Protocol):
    """A generator the pipeline fine-tunes itself (the built-in one): sample, ``save(path)`` and
    ``training_data``/``loss`` for ``generator.finetune.finetune``."""

    def save(self, path): ...
