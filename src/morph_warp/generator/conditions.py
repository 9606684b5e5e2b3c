"""Conditions (text prompts) to generate for: procedural captions or a prompt file.

:func:`procedural_conditions` gives the captions the procedural source writes
(``morph_warp.motion.procedural``): caption ``i`` of seed ``s`` is exactly the label of
``generate_clip(s, i, ...)`` (only the clip spec is sampled, nothing is built), so conditions drawn
with another seed than the pretraining set's are held-out *draws* of the same caption grammar.
"""

from __future__ import annotations

from pathlib import Path

from morph_warp.errors import InputError


def procedural_conditions(count: int, seed: int, seconds: float = 4.0, exclude=(), categories=None) -> list[str]:
    """``count`` procedural captions for seed ``seed`` (clip indices 0, 1, ...), skipping any caption
    in ``exclude`` (so held-out prompts can avoid the training prompts word for word).

    Args:
        count: how many.
        seed: the set seed (as ``morph-warp generate --seed``).
        seconds: the clip duration the specs are sampled for (captions depend on it a little).
        exclude: captions not to return.
        categories: categories to draw from (default: all of ``procedural.CATEGORIES``).

    Raises:
        ValueError: ``exclude`` leaves too few distinct captions (more than 50 x count draws needed).
    """
    from morph_warp.motion.procedural import CATEGORIES, MIN_SECONDS, clip_rng, sample_spec

    cats = tuple(categories or CATEGORIES)
    skip = set(exclude)
    out: list[str] = []
    index = 0
    while len(out) < count:
        if index > 50 * max(count, 1) + 100:
            raise ValueError(f"could not draw {count} captions outside the {len(skip)} excluded ones")
        rng = clip_rng(seed, index)
        category = cats[int(rng.integers(len(cats)))]
        spec = sample_spec(rng, category, max(float(seconds), MIN_SECONDS), 20.0, seed=[int(seed), index])
        index += 1
        if spec.label not in skip:
            out.append(spec.label)
    return out


def read_prompts(path) -> list[str]:
    """The prompts of a text file: one per line, blank lines and lines starting with ``#`` skipped.

    Raises:
        InputError: missing or unreadable file, or no prompts in it.
    """
    p = Path(path)
    try:
        lines = p.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise InputError(p, "no such prompt file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(p, f"unreadable prompt file ({type(err).__name__})") from None
    prompts = [line.strip() for line in lines if line.strip() and not line.lstrip().startswith("#")]
    if not prompts:
        raise InputError(p, "the prompt file holds no prompts")
    return prompts


def write_prompts(path, prompts) -> Path:
    """Write prompts one per line (line breaks inside a prompt become spaces), atomically."""
    from morph_warp.atomic import write_text_atomic

    write_text_atomic(path, "".join(" ".join(str(p).split()) + "\n" for p in prompts))
    return Path(path)
