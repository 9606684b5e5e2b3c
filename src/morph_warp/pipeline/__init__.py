"""Training and refinement pipelines built from the ``sim``, ``rl`` and ``prior`` layers.

- :mod:`morph_warp.pipeline.train` — stage 1: ``TrainConfig``, ``resolve_config``, ``train`` (PPO imitation
  with the Motion VAE prior, checkpoints, history, curves, metrics, rerun recording).
- :mod:`morph_warp.pipeline.checkpoint` — atomic, ``weights_only``-loadable training checkpoints.
- :mod:`morph_warp.pipeline.recording` — rollout traces and their ``.rrd`` recordings.
- :mod:`morph_warp.pipeline.curves` — the training-curve PNG.
- :mod:`morph_warp.pipeline.config_dicts` — config dataclasses to and from plain dicts.

Nothing is imported here, so the command line can load a submodule without torch or Warp.
"""
