"""Hard-negative clip sampling: per-clip weights that double on failure, and weighted draws.

Weights (C,) float32 start at 1. After every policy step each clip with at least one failed world
(terminated early) has its weight doubled once, capped at ``max_weight``. Worlds that need a reset
draw a clip with probability weight / sum(weights) (inverse CDF on the inclusive prefix sum) and a
start frame uniformly in [0, length - 2], so at least one transition remains.
"""

from __future__ import annotations

import numpy as np
import warp as wp


@wp.kernel
def mark_failures_kernel(
    terminated: wp.array[wp.int32],
    world_clip: wp.array[wp.int32],
    # outputs
    clip_failed: wp.array[wp.int32],
):
    w = wp.tid()
    if terminated[w] != 0:
        clip_failed[world_clip[w]] = 1


@wp.kernel
def update_weights_kernel(
    max_weight: float,
    # outputs
    clip_failed: wp.array[wp.int32],
    weights: wp.array[float],
):
    c = wp.tid()
    if clip_failed[c] != 0:
        weights[c] = wp.min(weights[c] * 2.0, max_weight)
        clip_failed[c] = 0


@wp.func
def search_cdf(cdf: wp.array[float], u: float) -> int:
    """Smallest index i with cdf[i] > u (cdf inclusive, non-decreasing)."""
    lo = int(0)
    hi = cdf.shape[0] - 1
    while lo < hi:
        mid = (lo + hi) // 2
        if cdf[mid] > u:
            hi = mid
        else:
            lo = mid + 1
    return lo


@wp.kernel
def sample_clips_kernel(
    need: wp.array[wp.int32],
    cdf: wp.array[float],
    clip_start: wp.array[wp.int32],
    clip_length: wp.array[wp.int32],
    seed: wp.array[wp.int32],
    random_start: int,
    # outputs
    world_clip: wp.array[wp.int32],
    frame: wp.array[wp.int32],
    clip_last: wp.array[wp.int32],
):
    w = wp.tid()
    if need[w] == 0:
        return
    state = wp.rand_init(seed[0], w)
    u = wp.randf(state) * cdf[cdf.shape[0] - 1]
    c = search_cdf(cdf, u)
    offset = int(0)
    if random_start != 0:
        offset = wp.min(int(wp.randf(state) * float(clip_length[c] - 1)), clip_length[c] - 2)
    world_clip[w] = c
    frame[w] = clip_start[c] + offset
    clip_last[w] = clip_start[c] + clip_length[c] - 1


def update_weights(terminated, world_clip, clip_failed, weights, max_weight: float = 2.0**20, device=None):
    """Double (once) the weight of every clip that failed in some world; clears ``clip_failed``."""
    if terminated.shape != world_clip.shape:
        raise ValueError(f"terminated {terminated.shape} and world_clip {world_clip.shape} differ")
    if clip_failed.shape != weights.shape:
        raise ValueError(f"clip_failed {clip_failed.shape} and weights {weights.shape} differ")
    wp.launch(mark_failures_kernel, dim=terminated.shape[0], inputs=[terminated, world_clip], outputs=[clip_failed], device=device)
    wp.launch(update_weights_kernel, dim=weights.shape[0], inputs=[float(max_weight)], outputs=[clip_failed, weights], device=device)


def sample_clips(need, weights, cdf, clip_start, clip_length, seed, world_clip, frame, clip_last, random_start=True, device=None):
    """Draw a clip and start frame for every world with ``need[w] != 0`` (see the module docstring)."""
    n = need.shape[0]
    for name, arr in (("world_clip", world_clip), ("frame", frame), ("clip_last", clip_last)):
        if arr.shape != (n,):
            raise ValueError(f"{name}: expected shape ({n},), got {arr.shape}")
    if not (weights.shape == cdf.shape == clip_start.shape == clip_length.shape):
        raise ValueError("weights, cdf, clip_start and clip_length must have the same shape (C,)")
    wp.utils.array_scan(weights, cdf, inclusive=True)
    wp.launch(
        sample_clips_kernel,
        dim=n,
        inputs=[need, cdf, clip_start, clip_length, seed, int(bool(random_start))],
        outputs=[world_clip, frame, clip_last],
        device=device,
    )


# numpy reference


def update_weights_numpy(terminated, world_clip, weights, max_weight: float = 2.0**20) -> np.ndarray:
    failed = np.zeros(weights.shape[0], bool)
    failed[world_clip[terminated != 0]] = True
    out = weights.copy()
    out[failed] = np.minimum(out[failed] * 2.0, max_weight)
    return out


def sample_clips_numpy(u_clip, u_frame, weights, clip_start, clip_length):
    """The draw for given uniform numbers (u_clip, u_frame) in [0, 1) -> (clip, frame, clip_last)."""
    cdf = np.cumsum(weights.astype(np.float64))
    c = np.searchsorted(cdf, u_clip * cdf[-1], side="right")
    c = np.minimum(c, len(weights) - 1)
    offset = np.minimum((u_frame * (clip_length[c] - 1)).astype(np.int64), clip_length[c] - 2)
    return c, clip_start[c] + offset, clip_start[c] + clip_length[c] - 1
