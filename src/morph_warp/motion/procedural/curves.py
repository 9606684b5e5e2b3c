"""Smooth time curves for the procedural generator (numpy, vectorised over frames).

Times are seconds; every function accepts an array of times and returns values per time.
"""

from __future__ import annotations

import numpy as np


def smoothstep(x: np.ndarray) -> np.ndarray:
    """Quintic smoothstep of ``x`` clipped to [0, 1]: 0 -> 0, 1 -> 1, zero 1st and 2nd derivatives at the ends."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


def ramp(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """Smoothstep from 0 at ``t0`` to 1 at ``t1`` (a step at t0 when t1 <= t0)."""
    if t1 <= t0:
        return (np.asarray(t) >= t0).astype(np.float64)
    return smoothstep((np.asarray(t) - t0) / (t1 - t0))


def envelope(t: np.ndarray, t0: float, t1: float, rise: float) -> np.ndarray:
    """1 inside [t0 + rise, t1 - rise], easing to 0 at ``t0`` and ``t1`` (rise shrinks to fit)."""
    rise = max(min(rise, 0.5 * (t1 - t0)), 1e-6)
    return ramp(t, t0, t0 + rise) * (1.0 - ramp(t, t1 - rise, t1))


def tween(t: np.ndarray, key_times, key_values) -> np.ndarray:
    """Keyframe curve: smoothstep interpolation between consecutive keys (zero velocity at each key).

    Args:
        t: (N,) times, seconds.
        key_times: (K,) increasing key times.
        key_values: (K, ...) values at the keys.

    Returns:
        (N, ...) values; before the first key the first value, after the last the last value.
    """
    kt = np.asarray(key_times, dtype=np.float64)
    kv = np.asarray(key_values, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    i = np.clip(np.searchsorted(kt, t, side="right") - 1, 0, len(kt) - 1)
    j = np.minimum(i + 1, len(kt) - 1)
    span = np.where(j > i, kt[j] - kt[i], 1.0)
    w = smoothstep(np.where(j > i, (t - kt[i]) / span, 0.0))
    w = w.reshape(w.shape + (1,) * (kv.ndim - 1))
    return kv[i] * (1.0 - w) + kv[j] * w


def hermite(t: np.ndarray, key_times, key_values, key_slopes) -> np.ndarray:
    """Piecewise cubic Hermite curve through keys with given slopes (C1; exact for polynomials up to
    degree 3, so a ballistic parabola between two keys is reproduced exactly).

    Args:
        t: (N,) times, seconds.
        key_times: (K,) increasing key times.
        key_values: (K,) values.
        key_slopes: (K,) derivatives (value per second).

    Returns:
        (N,) values, held constant outside the keys.
    """
    kt = np.asarray(key_times, dtype=np.float64)
    kv = np.asarray(key_values, dtype=np.float64)
    ks = np.asarray(key_slopes, dtype=np.float64)
    t = np.clip(np.asarray(t, dtype=np.float64), kt[0], kt[-1])
    i = np.clip(np.searchsorted(kt, t, side="right") - 1, 0, len(kt) - 2)
    h = kt[i + 1] - kt[i]
    s = (t - kt[i]) / h
    s2, s3 = s * s, s * s * s
    return (
        (2 * s3 - 3 * s2 + 1) * kv[i]
        + (s3 - 2 * s2 + s) * h * ks[i]
        + (-2 * s3 + 3 * s2) * kv[i + 1]
        + (s3 - s2) * h * ks[i + 1]
    )


def bump(s: np.ndarray) -> np.ndarray:
    """sin(pi s)^2 on s in [0, 1] (0 outside): rises and falls with zero slope at both ends."""
    s = np.asarray(s, dtype=np.float64)
    return np.where((s > 0.0) & (s < 1.0), np.sin(np.pi * np.clip(s, 0.0, 1.0)) ** 2, 0.0)


def smooth_noise(t: np.ndarray, rng: np.random.Generator, frequency: float, count: int = 1) -> np.ndarray:
    """Band-limited noise (N, count) of unit-ish amplitude: a sum of three sines near ``frequency`` Hz
    with random phases (deterministic given ``rng``)."""
    t = np.asarray(t, dtype=np.float64)[:, None]
    out = np.zeros((t.shape[0], count))
    for k in range(3):
        f = frequency * rng.uniform(0.6, 1.6, size=count)
        out += np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi, size=count)) / 1.7
    return out


def unwrap_lerp(a: float, b: float, w: np.ndarray) -> np.ndarray:
    """Angles from ``a`` to ``b`` radians along the shorter way, at fractions ``w``."""
    d = (b - a + np.pi) % (2 * np.pi) - np.pi
    return a + d * np.asarray(w)
