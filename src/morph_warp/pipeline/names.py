"""Unique names for output files and prims made from clip names."""

from __future__ import annotations


def unique_names(bases) -> list[str]:
    """``bases`` with repeats made unique in order: the second ``a`` becomes ``a_2``, the third ``a_3`` (skipping
    any name already taken)."""
    out, seen = [], set()
    for base in bases:
        name, n = base, 2
        while name in seen:
            name, n = f"{base}_{n}", n + 1
        seen.add(name)
        out.append(name)
    return out
