"""Hard-negative clip weights and weighted clip draws (``kernels/sampling.py``) against numpy."""

import numpy as np
import pytest
import warp as wp

from morph_warp.kernels import sampling as K

wp.config.enable_backward = False
wp.config.log_level = wp.LOG_WARNING

DEV = "cpu"
# a leading, a middle and a trailing zero-weight clip; one clip of length 2 (only offset 0 is possible)
WEIGHTS = np.array([0.0, 1.0, 2.0, 0.0, 4.0, 1.0, 0.0], np.float32)
LENGTHS = np.array([5, 2, 9, 4, 6, 13, 3], np.int32)
STARTS = np.concatenate([[0], np.cumsum(LENGTHS)[:-1]]).astype(np.int32)


def _i32(a):
    return wp.array(np.asarray(a, dtype=np.int32), dtype=wp.int32, device=DEV)


def _f32(a):
    return wp.array(np.asarray(a, dtype=np.float32), dtype=wp.float32, device=DEV)


@wp.kernel
def _search_kernel(cdf: wp.array[float], u: wp.array[float], out: wp.array[wp.int32]):
    i = wp.tid()
    out[i] = K.search_cdf(cdf, u[i] * cdf[cdf.shape[0] - 1])


@wp.kernel
def _uniforms_kernel(seed: wp.array[wp.int32], u_clip: wp.array[float], u_frame: wp.array[float], u_first: wp.array[float]):
    """The uniforms ``sample_clips_kernel`` may draw for world w, in its order (same seed and sequence)."""
    w = wp.tid()
    state = wp.rand_init(seed[0], w)
    u_clip[w] = wp.randf(state)
    u_frame[w] = wp.randf(state)
    u_first[w] = wp.randf(state)


def _uniforms(n, seed):
    """(u_clip, u_frame, u_first) (n,) float64 replayed from the kernel's random sequence."""
    u = [wp.zeros(n, dtype=wp.float32, device=DEV) for _ in range(3)]
    wp.launch(_uniforms_kernel, dim=n, inputs=[_i32([seed]), *u], device=DEV)
    return [a.numpy().astype(np.float64) for a in u]


def _sample(need, seed, random_start, weights=WEIGHTS, sentinel=-5, first_frame_share=0.0, scale=None):
    n = len(need)
    out = [wp.full(n, sentinel, dtype=wp.int32, device=DEV) for _ in range(3)]
    cdf = wp.zeros(len(weights), dtype=wp.float32, device=DEV)
    scaled = None if scale is None else wp.zeros(len(weights), dtype=wp.float32, device=DEV)
    K.sample_clips(_i32(need), _f32(weights), cdf, _i32(STARTS), _i32(LENGTHS), _i32([seed]), *out,
                   random_start=random_start, first_frame_share=first_frame_share,
                   scale=None if scale is None else _f32(scale), scaled=scaled, device=DEV)
    return cdf.numpy(), *(a.numpy() for a in out)


# ------------------------------------------------------------------ weights


def test_count_outcomes_matches_numpy_over_steps():
    rng = np.random.default_rng(1)
    c_count, n = 6, 200
    ended, failed = (wp.zeros(c_count, dtype=wp.int32, device=DEV) for _ in range(2))
    expect_e, expect_f = np.zeros(c_count, np.int64), np.zeros(c_count, np.int64)
    for _ in range(3):
        world_clip = rng.integers(0, c_count - 1, size=n).astype(np.int32)  # the last clip is never played
        done = rng.integers(0, 2, size=n).astype(np.int32)
        terminated = (done * rng.integers(0, 2, size=n)).astype(np.int32)
        terminated[:3] = 1  # terminated but not done (cannot happen in the env): not counted
        done[:3] = 0
        K.count_outcomes(_i32(done), _i32(terminated), _i32(world_clip), ended, failed, device=DEV)
        e, f = K.count_outcomes_numpy(done, terminated, world_clip, c_count)
        expect_e, expect_f = expect_e + e, expect_f + f
        np.testing.assert_array_equal(ended.numpy(), expect_e)
        np.testing.assert_array_equal(failed.numpy(), expect_f)
    assert expect_e[-1] == 0 and (expect_f <= expect_e).all() and expect_f.sum() > 0


def test_update_weights_matches_numpy_follows_rates_and_clears_counts():
    rng = np.random.default_rng(2)
    c_count = 64
    weights = rng.uniform(0.01, 1.0, c_count).astype(np.float32)
    ended_np = rng.integers(0, 50, c_count).astype(np.int32)
    ended_np[:4] = 0  # no ended episode: weight unchanged
    failed_np = (ended_np * rng.uniform(0, 1, c_count)).astype(np.int32)
    w_arr, e_arr, f_arr = _f32(weights), _i32(ended_np), _i32(failed_np)
    K.update_weights(e_arr, f_arr, w_arr, smoothing=0.3, floor=0.05, device=DEV)
    expect = K.update_weights_numpy(ended_np, failed_np, weights, smoothing=0.3, floor=0.05)
    np.testing.assert_allclose(w_arr.numpy(), expect, rtol=1e-6)
    np.testing.assert_array_equal(e_arr.numpy(), 0)
    np.testing.assert_array_equal(f_arr.numpy(), 0)
    # the reference itself: untouched without episodes, the floor holds, and repeated updates with the
    # same counts converge to the Laplace-smoothed rate whatever the start
    np.testing.assert_array_equal(expect[:4], weights[:4])
    assert expect.min() >= 0.05 - 1e-7
    w = np.array([1.0, 0.02, 0.5], np.float32)
    e, f = np.array([98, 98, 8]), np.array([48, 98, 0])
    for _ in range(200):
        w = K.update_weights_numpy(e, f, w, smoothing=0.1, floor=0.02)
    np.testing.assert_allclose(w, [0.49, 0.99, 0.1], rtol=1e-4)


def test_weights_do_not_feed_back_on_draw_frequency():
    """Two clips that fail at the same rate keep equal weights even when one is drawn 10x as often (the
    old doubling-per-failure weights diverged exactly there)."""
    w = np.array([0.3, 0.9], np.float32)
    for _ in range(100):
        w = K.update_weights_numpy(np.array([1000, 100]), np.array([500, 50]), w)
    assert abs(w[0] - w[1]) < 0.01 and abs(w[0] - 0.5) < 0.01


def test_update_weights_rejects_bad_shapes_and_settings():
    with pytest.raises(ValueError):
        K.count_outcomes(_i32([0, 1]), _i32([0]), _i32([0, 0]), _i32([0]), _i32([0]), device=DEV)
    with pytest.raises(ValueError):
        K.count_outcomes(_i32([0]), _i32([0]), _i32([0]), _i32([0, 0]), _i32([0]), device=DEV)
    with pytest.raises(ValueError):
        K.update_weights(_i32([0, 0]), _i32([0, 0]), _f32([1, 1, 1]), device=DEV)
    with pytest.raises(ValueError):
        K.update_weights(_i32([0]), _i32([0]), _f32([1]), smoothing=0.0, device=DEV)


# ------------------------------------------------------------------ inverse CDF


def test_search_cdf_matches_sample_clips_numpy_for_given_uniforms():
    cdf = np.cumsum(WEIGHTS.astype(np.float64))  # [0, 1, 3, 3, 7, 8, 8]
    total = cdf[-1]
    # u * total exactly on every cdf value below the total, and the largest uniform randf returns
    boundaries = np.concatenate([np.unique(cdf[cdf < total]) / total, [1.0 - 2.0**-24]])
    rng = np.random.default_rng(2)
    u = np.concatenate([boundaries, rng.random(200)]).astype(np.float32)
    out = wp.zeros(len(u), dtype=wp.int32, device=DEV)
    wp.launch(_search_kernel, dim=len(u), inputs=[_f32(cdf), _f32(u), out], device=DEV)
    got = out.numpy()
    c, _, _ = K.sample_clips_numpy(u.astype(np.float64), np.zeros(len(u)), WEIGHTS, STARTS, LENGTHS)
    np.testing.assert_array_equal(got, c)
    # semantics: the smallest i with cdf[i] > u * total, so zero-weight clips are never hit, even on boundaries
    smallest = np.array([np.flatnonzero(cdf > x * total)[0] for x in u.astype(np.float64)])
    np.testing.assert_array_equal(got, smallest)
    assert np.all(WEIGHTS[got] > 0)
    np.testing.assert_array_equal(got[: len(boundaries)], [1, 2, 4, 5, 5])


def test_sample_clips_matches_numpy_with_replayed_uniforms():
    n, seed = 300, 77
    need = np.ones(n, np.int32)
    cdf, clip, frame, last = _sample(need, seed, random_start=True)
    np.testing.assert_allclose(cdf, np.cumsum(WEIGHTS))
    u_clip, u_frame, _ = _uniforms(n, seed)
    e_clip, e_frame, e_last = K.sample_clips_numpy(u_clip, u_frame, WEIGHTS, STARTS, LENGTHS)
    np.testing.assert_array_equal(clip, e_clip)
    np.testing.assert_array_equal(frame, e_frame)
    np.testing.assert_array_equal(last, e_last)
    # the same seed draws the same clips; another seed draws others
    again = _sample(need, seed, random_start=True)
    np.testing.assert_array_equal(again[1], clip)
    np.testing.assert_array_equal(again[2], frame)
    other = _sample(need, seed + 1, random_start=True)
    assert not np.array_equal(other[1], clip)


# ------------------------------------------------------------------ sample_clips


def test_sample_clips_only_touches_needy_worlds_and_is_consistent():
    rng = np.random.default_rng(3)
    n, sentinel = 200, -5
    need = rng.integers(0, 2, size=n).astype(np.int32)
    need[:4] = [0, 1, 0, 2]  # any non-zero value asks for a reset
    _, clip, frame, last = _sample(need, 5, random_start=True, sentinel=sentinel)
    off, on = need == 0, need != 0
    assert np.all(clip[off] == sentinel) and np.all(frame[off] == sentinel) and np.all(last[off] == sentinel)
    c = clip[on]
    assert np.all((c >= 0) & (c < len(WEIGHTS))) and np.all(WEIGHTS[c] > 0)
    assert np.all(frame[on] >= STARTS[c]) and np.all(frame[on] <= STARTS[c] + LENGTHS[c] - 2)
    np.testing.assert_array_equal(last[on], STARTS[c] + LENGTHS[c] - 1)
    assert np.all(frame[on] < last[on])  # at least one transition remains


def test_sample_clips_without_random_start_begins_at_clip_start():
    n = 300
    _, clip, frame, last = _sample(np.ones(n, np.int32), 9, random_start=False)
    np.testing.assert_array_equal(frame, STARTS[clip])
    np.testing.assert_array_equal(last, STARTS[clip] + LENGTHS[clip] - 1)
    assert np.all(WEIGHTS[clip] > 0)
    assert len(np.unique(clip)) == np.count_nonzero(WEIGHTS)


def test_sample_clips_frequencies_follow_weights():
    n = 20000
    _, clip, frame, _ = _sample(np.ones(n, np.int32), 12345, random_start=True)
    freq = np.bincount(clip, minlength=len(WEIGHTS)) / n
    p = WEIGHTS / WEIGHTS.sum()
    assert np.all(freq[WEIGHTS == 0] == 0), "zero-weight clips must never be drawn"
    # binomial standard deviation <= 0.0035 at n = 20000: 0.012 is > 3 sigma for every clip
    np.testing.assert_allclose(freq, p, atol=0.012)
    nz = WEIGHTS > 0
    np.testing.assert_allclose(freq[nz] / p[nz], 1.0, atol=0.15)
    # start offsets are uniform over [0, length - 2] within each clip
    for c in np.flatnonzero(nz):
        offs = frame[clip == c] - STARTS[c]
        counts = np.bincount(offs, minlength=LENGTHS[c] - 1)
        assert len(counts) == LENGTHS[c] - 1, f"clip {c}: offset beyond length - 2"
        expect = len(offs) / (LENGTHS[c] - 1)
        assert np.all(np.abs(counts - expect) < 5 * np.sqrt(expect) + 1), f"clip {c}: offsets {counts}"


@pytest.mark.parametrize("share", [0.3, 1.0])
def test_first_frame_share_matches_numpy_with_replayed_uniforms(share):
    n, seed = 400, 31
    _, clip, frame, last = _sample(np.ones(n, np.int32), seed, random_start=True, first_frame_share=share)
    u_clip, u_frame, u_first = _uniforms(n, seed)
    e_clip, e_frame, e_last = K.sample_clips_numpy(u_clip, u_frame, WEIGHTS, STARTS, LENGTHS, u_first=u_first,
                                                   first_share=share)
    np.testing.assert_array_equal(clip, e_clip)
    np.testing.assert_array_equal(frame, e_frame)
    np.testing.assert_array_equal(last, e_last)
    # share 0 draws exactly what a run before the share drew (the third uniform is not taken)
    base = _sample(np.ones(n, np.int32), seed, random_start=True)
    zero = _sample(np.ones(n, np.int32), seed, random_start=True, first_frame_share=0.0)
    np.testing.assert_array_equal(base[2], zero[2])
    if share == 1.0:  # every draw at its clip's start, as without random starts, with the same clips
        np.testing.assert_array_equal(frame, STARTS[clip])
        np.testing.assert_array_equal(clip, _sample(np.ones(n, np.int32), seed, random_start=False)[1])


def test_first_frame_share_frequency_and_bounds():
    n, share = 20000, 0.25
    _, clip, frame, _ = _sample(np.ones(n, np.int32), 4242, random_start=True, first_frame_share=share)
    first = frame == STARTS[clip]
    # a uniform draw also lands on offset 0 with probability 1 / (length - 1)
    expect = np.mean(share + (1.0 - share) / (LENGTHS[clip] - 1))
    assert abs(first.mean() - expect) < 0.015, (first.mean(), expect)  # binomial sd 0.003
    long_clip = clip == 5  # 13 frames: the other offsets stay uniform
    offs = frame[long_clip & ~first] - STARTS[5]
    assert offs.min() >= 1 and offs.max() == LENGTHS[5] - 2
    for bad in (-0.1, 1.5):
        with pytest.raises(ValueError, match="first_frame_share"):
            _sample(np.ones(4, np.int32), 1, random_start=True, first_frame_share=bad)


# ------------------------------------------------------------------ per-clip scale (train's --motion-weights)


def test_scaled_draws_match_numpy_on_random_weights_and_scales():
    rng = np.random.default_rng(8)
    n, seed = 500, 19
    weights = rng.uniform(0.02, 1.0, len(WEIGHTS)).astype(np.float32)
    scale = rng.uniform(0.1, 8.0, len(WEIGHTS)).astype(np.float32)
    cdf, clip, frame, last = _sample(np.ones(n, np.int32), seed, random_start=True, weights=weights, scale=scale,
                                     first_frame_share=0.3)
    np.testing.assert_allclose(cdf, np.cumsum(weights.astype(np.float64) * scale), rtol=1e-6)
    u_clip, u_frame, u_first = _uniforms(n, seed)
    e_clip, e_frame, e_last = K.sample_clips_numpy(u_clip, u_frame, weights, STARTS, LENGTHS, u_first=u_first,
                                                   first_share=0.3, scale=scale)
    np.testing.assert_array_equal(clip, e_clip)
    np.testing.assert_array_equal(frame, e_frame)
    np.testing.assert_array_equal(last, e_last)
    # a scale of ones draws exactly the unscaled clips
    ones = _sample(np.ones(n, np.int32), seed, random_start=True, weights=weights, scale=np.ones(len(WEIGHTS)))
    plain = _sample(np.ones(n, np.int32), seed, random_start=True, weights=weights)
    np.testing.assert_array_equal(ones[1], plain[1])


def test_scaled_draw_frequencies_follow_weight_times_scale():
    n = 20000
    scale = np.array([5.0, 4.0, 0.5, 3.0, 1.0, 2.0, 9.0], np.float32)  # zero-weight clips stay undrawn
    _, clip, _, _ = _sample(np.ones(n, np.int32), 2024, random_start=True, scale=scale)
    p = WEIGHTS * scale / (WEIGHTS * scale).sum()
    freq = np.bincount(clip, minlength=len(WEIGHTS)) / n
    assert np.all(freq[WEIGHTS == 0] == 0)
    np.testing.assert_allclose(freq, p, atol=0.012)  # binomial sd <= 0.0035


def test_scale_needs_its_scratch_array_of_the_same_shape():
    out = [wp.zeros(2, dtype=wp.int32, device=DEV) for _ in range(3)]
    args = (_i32([1, 1]), _f32(WEIGHTS), wp.zeros(len(WEIGHTS), dtype=wp.float32, device=DEV), _i32(STARTS),
            _i32(LENGTHS), _i32([0]), *out)
    with pytest.raises(ValueError, match="scratch"):
        K.sample_clips(*args, scale=_f32(np.ones(len(WEIGHTS))), device=DEV)
    with pytest.raises(ValueError, match="scratch"):
        K.sample_clips(*args, scale=_f32(np.ones(3)), scaled=wp.zeros(3, dtype=wp.float32, device=DEV), device=DEV)
