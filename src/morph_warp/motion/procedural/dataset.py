"""Writing a procedural set to disk: one file per clip and a ``manifest.json``.

Layout of ``out/``:

- ``format="ours"``: ``clips/proc_<index:06d>.npz`` (morph-warp motion files, one clip each, with
  rotations and root translation unless ``bone_drift`` dropped them);
- ``format="humanml3d"``: HumanML3D's own layout, as ``morph-warp refine --humanml3d`` writes it:
  ``new_joints/proc_<index:06d>.npy`` (float32 (T, 22, 3), Y-up metres; the format has no fps field and is read as
  20 fps), ``texts/proc_<index:06d>.txt`` (HumanML3D's caption line ``caption#tokens#0.0#0.0``; the tokens are the
  caption's words tagged ``/OTHER``, there is no part-of-speech tagger here) and ``all.txt`` (the names; until
  2026-12-25 the joints went to ``joints/`` and there was no ``all.txt``);
- ``manifest.json``: the settings and, per clip, ``file``, ``name``, ``label``, ``category``,
  ``artifacts`` (the records of ``morph_warp.motion.artifacts``), ``fps`` (the labelled rate),
  ``frames`` (and ``text`` for HumanML3D).

Every file is written atomically (temporary file, then rename). Clip ``i`` depends only on
``(seed, i)``, so any number of worker processes produce identical sets.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from morph_warp.atomic import write_text_atomic
from morph_warp.motion.artifacts import apply_artifacts, random_artifacts
from morph_warp.motion.formats import write_motions
from morph_warp.motion.formats.humanml3d import caption_line
from morph_warp.motion.procedural.compose import CATEGORIES, GENERATOR, generate_clip

FORMATS = ("ours", "humanml3d")
HUMANML3D_FPS = 20.0
MANIFEST_VERSION = 1


@dataclass
class SetConfig:
    """What to generate.

    Attributes:
        out: output directory.
        count: number of clips.
        seed: set seed; clip ``i`` uses the seed words ``(seed, i)``.
        categories: categories to draw from (uniformly), names from ``CATEGORIES``.
        seconds: clip duration before artifacts, seconds.
        fps: frame rate of the clips (HumanML3D files must be 20).
        artifacts: ``{}`` for clean clips, ``{name: strength}`` applied to every clip, or the
            string ``"random"`` for a random mix per clip (``random_artifacts``).
        clean_share: with ``"random"``, the share of clips left clean.
        format: "ours" or "humanml3d".
    """

    out: Path
    count: int
    seed: int = 0
    categories: tuple = CATEGORIES
    seconds: float = 10.0
    fps: float = 30.0
    artifacts: dict | str = field(default_factory=dict)
    clean_share: float = 0.2
    format: str = "ours"

    def check(self) -> None:
        if self.format not in FORMATS:
            raise ValueError(f"unknown format '{self.format}' (known: {', '.join(FORMATS)})")
        if self.format == "humanml3d" and self.fps != HUMANML3D_FPS:
            raise ValueError(f"HumanML3D joint files are read as {HUMANML3D_FPS:g} fps; generate them at that rate")
        unknown = set(self.categories) - set(CATEGORIES)
        if unknown or not self.categories:
            raise ValueError(f"unknown or no categories {sorted(unknown)} (known: {', '.join(CATEGORIES)})")
        if self.count < 1:
            raise ValueError(f"count must be >= 1, got {self.count}")


def make_clip(config: SetConfig, index: int):
    """Clip ``index`` of the set with its artifacts applied -> (Motion, artifact dict)."""
    motion = generate_clip(config.seed, index, config.categories, config.seconds, config.fps)
    rng = np.random.default_rng([int(config.seed), int(index), 1])
    chosen = random_artifacts(rng, config.clean_share) if config.artifacts == "random" else dict(config.artifacts)
    if chosen:
        motion = apply_artifacts(motion, chosen, rng)
    return motion, chosen


def write_clip(config: SetConfig, index: int) -> dict:
    """Make clip ``index``, write its file(s) under ``config.out``, return its manifest entry."""
    motion, _ = make_clip(config, index)
    out = Path(config.out)
    name = motion.name
    entry = {"name": name, "label": motion.condition, "category": motion.source["category"],
             "artifacts": motion.source.get("artifacts", []), "fps": motion.fps, "frames": motion.frame_count}
    if config.format == "ours":
        rel = f"clips/{name}.npz"
        write_motions(out / rel, [motion], format="ours")
    else:
        rel = f"new_joints/{name}.npy"
        write_motions(out / rel, [motion], format="humanml3d")
        text_rel = f"texts/{name}.txt"
        write_text_atomic(out / text_rel, caption_line(motion.condition) + "\n")
        entry["text"] = text_rel
    entry["file"] = rel
    return entry


def _write_clip_star(args) -> dict:
    return write_clip(*args)


def generate_set(config: SetConfig, workers: int = 1, progress=None) -> dict:
    """Generate and write a whole set, then its manifest.

    Args:
        config: the set (checked; ValueError on bad settings).
        workers: worker processes (1: in this process).
        progress: optional ``callable(iterable, total) -> iterable`` wrapping the per-clip results
            (a progress bar).

    Returns:
        The manifest (also written to ``config.out / "manifest.json"``), with ``seconds_taken``.
    """
    config.check()
    out = Path(config.out)
    (out / ("clips" if config.format == "ours" else "new_joints")).mkdir(parents=True, exist_ok=True)
    if config.format == "humanml3d":
        (out / "texts").mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    jobs = ((config, i) for i in range(config.count))
    wrap = progress or (lambda it, total: it)
    if workers > 1:
        import multiprocessing as mp

        with mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn").Pool(workers) as pool:
            entries = list(wrap(pool.imap(_write_clip_star, jobs, chunksize=4), config.count))
    else:
        entries = [write_clip(c, i) for c, i in wrap(jobs, config.count)]
    manifest = {
        "generator": GENERATOR,
        "manifest_version": MANIFEST_VERSION,
        "format": config.format,
        "seed": int(config.seed),
        "count": int(config.count),
        "seconds": float(config.seconds),
        "fps": float(config.fps),
        "categories": list(config.categories),
        "artifacts": config.artifacts if isinstance(config.artifacts, str) else dict(config.artifacts),
        "clean_share": float(config.clean_share) if config.artifacts == "random" else None,
        "clips": entries,
    }
    if config.format == "humanml3d":
        write_text_atomic(out / "all.txt", "".join(f"{e['name']}\n" for e in entries))
    write_text_atomic(out / "manifest.json", json.dumps(manifest, indent=1) + "\n")
    manifest["seconds_taken"] = time.perf_counter() - start
    return manifest
