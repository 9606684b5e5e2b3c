"""Hard-negative clip sampling: per-clip weights that follow each clip's failure rate, and weighted draws.

Every policy step adds each ended episode (and each that ended by early termination, a failure) to its
clip's counts. Once per iteration the trainer calls :func:`update_weights`: a clip with ``e`` ended
episodes of which ``f`` failed moves its weight (C,) float32, starting at 1, to
``max(floor, (1 - smoothing) * w + smoothing * (f + 1) / (e + 2))`` (a Laplace-smoothed failure rate);
clips with no ended episode keep theirs. Weights follow the failure *rate*, not the failure count: a
count grows with how often a clip is drawn, so doubling on every failure fed back on itself and starved
clips (14 shared clips, 8,192 worlds, H100: from iteration 50 on the least weight sat at the 1e-3 floor of the
old per-iteration rescale, the mean at 0.71 of the largest, so about 4 clips were hardly drawn).
The floor keeps mastered clips in the draw.

Worlds that need a reset draw a clip with probability weight / sum(weights) (inverse CDF on the
inclusive prefix sum; with a per-clip ``scale``, e.g. training's ``--motion-weights``, weight * scale in place of
weight) and a start frame uniformly in [0, length - 2], so at least one transition remains;
with a first-frame share s, a draw starts at the clip's first frame with probability s instead (refine and
training's evaluation simulate every clip from there). s = 1: every draw (no random start).
"""

from __future__ import annotations

import numpy as np
import warp as wp

SMOOTHING = 0.1
"""weight of one iteration's failure rate in the moving average"""
FLOOR = 0.02
"""least weight of a clip (a clip that always fails tends to 1)"""


@wp.kernel
def count_outcomes_kernel(
    done: wp.array[wp.int32],
    terminated: wp.array[wp.int32],
    world_clip: wp.array[wp.int32],
    # outputs
    clip_ended: wp.array[wp.int32],
    clip_failed: wp.array[wp.int32],
):
    w = wp.tid()
    if done[w] != 0:
        c = world_clip[w]
        wp.atomic_add(clip_ended, c, 1)
        if terminated[w] != 0:
            wp.atomic_add(clip_failed, c, 1)


@wp.kernel
def update_weights_kernel(
    smoothing: float,
    floor: float,
    # outputs
    clip_ended: wp.array[wp.int32],
    clip_failed: wp.array[wp.int32],
    weights: wp.array[float],
):
    c = wp.tid()
    ended = clip_ended[c]
    if ended > 0:
        rate = (float(clip_failed[c]) + 1.0) / (float(ended) + 2.0)
        weights[c] = wp.max((1.0 - smoothing) * weights[c] + smoothing * rate, floor)
    clip_ended[c] = 0
    clip_failed[c] = 0


@wp.kernel
def scale_weights_kernel(
    weights: wp.array[float],
    scale: wp.array[float],
    # outputs
    scaled: wp.array[float],
):
    c = wp.tid()
    scaled[c] = weights[c] * scale[c]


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
    first_share: float,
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
    if first_share < 1.0:
        offset = wp.min(int(wp.randf(state) * float(clip_length[c] - 1)), clip_length[c] - 2)
        # the third uniform is drawn only for 0 < share < 1, so share 0 keeps the draws of runs before the share
        if first_share > 0.0:
            if wp.randf(state) < first_share:
                offset = 0
    world_clip[w] = c
    frame[w] = clip_start[c] + offset
    clip_last[w] = clip_start[c] + clip_length[c] - 1


def count_outcomes(done, terminated, world_clip, clip_ended, clip_failed, device=None):
    """Add this step's ended episodes (``done``) and failures (``terminated``) to each clip's counts."""
    if not (done.shape == terminated.shape == world_clip.shape):
        raise ValueError(f"done {done.shape}, terminated {terminated.shape} and world_clip {world_clip.shape} differ")
    if clip_ended.shape != clip_failed.shape:
        raise ValueError(f"clip_ended {clip_ended.shape} and clip_failed {clip_failed.shape} differ")
    wp.launch(count_outcomes_kernel, dim=done.shape[0], inputs=[done, terminated, world_clip],
              outputs=[clip_ended, clip_failed], device=device)


def update_weights(clip_ended, clip_failed, weights, smoothing: float = SMOOTHING, floor: float = FLOOR, device=None):
    """Move each clip's weight towards its smoothed failure rate (module docstring); clears the counts."""
    if not (clip_ended.shape == clip_failed.shape == weights.shape):
        raise ValueError(f"clip_ended {clip_ended.shape}, clip_failed {clip_failed.shape} and weights {weights.shape} differ")
    if not (0.0 < smoothing <= 1.0 and 0.0 < floor <= 1.0):
        raise ValueError(f"smoothing must be in (0, 1] and floor in (0, 1], got {smoothing}, {floor}")
    wp.launch(update_weights_kernel, dim=weights.shape[0], inputs=[float(smoothing), float(floor)],
              outputs=[clip_ended, clip_failed, weights], device=device)


def sample_clips(need, weights, cdf, clip_start, clip_length, seed, world_clip, frame, clip_last, random_start=True,
                 first_frame_share: float = 0.0, scale=None, scaled=None, device=None):
    """Draw a clip and start frame for every world with ``need[w] != 0`` (see the module docstring).

    ``random_start`` False starts every draw at its clip's first frame; otherwise ``first_frame_share`` in [0, 1] of
    the draws do. ``scale`` (C,) float32, with its scratch array ``scaled`` (C,) float32: clips are drawn in
    proportion to ``weights * scale`` (None: to ``weights``)."""
    n = need.shape[0]
    if not 0.0 <= first_frame_share <= 1.0:
        raise ValueError(f"first_frame_share must be in [0, 1], got {first_frame_share}")
    for name, arr in (("world_clip", world_clip), ("frame", frame), ("clip_last", clip_last)):
        if arr.shape != (n,):
            raise ValueError(f"{name}: expected shape ({n},), got {arr.shape}")
    if not (weights.shape == cdf.shape == clip_start.shape == clip_length.shape):
        raise ValueError("weights, cdf, clip_start and clip_length must have the same shape (C,)")
    if scale is not None:
        if scaled is None or not (scale.shape == scaled.shape == weights.shape):
            raise ValueError("scale and its scratch array scaled must both have the weights' shape (C,)")
        wp.launch(scale_weights_kernel, dim=weights.shape[0], inputs=[weights, scale], outputs=[scaled], device=device)
        weights = scaled
    wp.utils.array_scan(weights, cdf, inclusive=True)
    wp.launch(
        sample_clips_kernel,
        dim=n,
        inputs=[need, cdf, clip_start, clip_length, seed, float(first_frame_share) if random_start else 1.0],
        outputs=[world_clip, frame, clip_last],
        device=device,
    )


# numpy reference


def count_outcomes_numpy(done, terminated, world_clip, clip_count: int):
    """(ended, failed) (C,) int64 counts of one step."""
    ended = np.bincount(world_clip[done != 0], minlength=clip_count)
    failed = np.bincount(world_clip[(done != 0) & (terminated != 0)], minlength=clip_count)
    return ended, failed


def update_weights_numpy(ended, failed, weights, smoothing: float = SMOOTHING, floor: float = FLOOR) -> np.ndarray:
    rate = (failed.astype(np.float64) + 1.0) / (ended.astype(np.float64) + 2.0)
    moved = np.maximum((1.0 - smoothing) * weights.astype(np.float64) + smoothing * rate, floor)
    return np.where(ended > 0, moved, weights).astype(np.float32)


def sample_clips_numpy(u_clip, u_frame, weights, clip_start, clip_length, u_first=None, first_share: float = 0.0,
                       scale=None):
    """The draw for given uniform numbers (u_clip, u_frame, u_first) in [0, 1) -> (clip, frame, clip_last);
    ``u_first`` is read only for 0 < ``first_share`` < 1, as the kernel draws it; ``scale`` (C,) multiplies the
    weights (float32 products, as the kernel forms them)."""
    if scale is not None:
        weights = np.asarray(weights, np.float32) * np.asarray(scale, np.float32)
    cdf = np.cumsum(weights.astype(np.float64))
    c = np.searchsorted(cdf, u_clip * cdf[-1], side="right")
    c = np.minimum(c, len(weights) - 1)
    offset = np.minimum((u_frame * (clip_length[c] - 1)).astype(np.int64), clip_length[c] - 2)
    if first_share >= 1.0:
        offset = np.zeros_like(offset)
    elif first_share > 0.0:
        offset = np.where(np.asarray(u_first) < first_share, 0, offset)
    return c, clip_start[c] + offset, clip_start[c] + clip_length[c] - 1
