"""Text conditions as token ids for the built-in generator: hashed words and word pairs.

A caption is lower-cased and split into words (``[a-z0-9']+``); its tokens are the words and the
pairs of neighbouring words ("walks", "forward", "walks forward"), each hashed with CRC-32 into
``buckets`` ids 1..buckets (0 is padding). No vocabulary is stored, so any prompt has ids (words
never seen in training land in buckets the model learnt little about), and the ids of a caption do
not depend on the machine or the Python hash seed.
"""

from __future__ import annotations

import re
import zlib

import numpy as np

_WORD = re.compile(r"[a-z0-9']+")


def tokens(text: str) -> list[str]:
    """The words and neighbouring word pairs of ``text`` (lower-cased)."""
    words = _WORD.findall(str(text).lower())
    return words + [f"{a} {b}" for a, b in zip(words, words[1:])]


def token_ids(texts, buckets: int, max_tokens: int = 64) -> np.ndarray:
    """(N, L) int64 hashed token ids of N captions, padded with 0 (L = longest, at most ``max_tokens``;
    at least 1, so an empty caption is one padding id)."""
    rows = [[1 + zlib.crc32(t.encode("utf-8")) % buckets for t in tokens(text)][:max_tokens] for text in texts]
    width = max(1, max((len(r) for r in rows), default=0))
    out = np.zeros((len(rows), width), np.int64)
    for i, r in enumerate(rows):
        out[i, : len(r)] = r
    return out
