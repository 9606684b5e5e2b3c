"""The lookahead observation kernel against its numpy twin on random data, and its column layout."""

import numpy as np
import warp as wp

from morph_warp.kernels import lookahead as L

wp.config.enable_backward = False
wp.config.log_level = wp.LOG_WARNING

N, B, F = 6, 24, 50


def _data(seed=5):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(N * B, 4))
    body_q = np.concatenate([rng.normal(size=(N * B, 3)), q / np.linalg.norm(q, axis=-1, keepdims=True)], -1).astype(np.float32)
    ref_pos = rng.normal(size=(F * B, 3)).astype(np.float32)
    frame = rng.integers(0, F - 1, size=N).astype(np.int32)
    clip_last = np.minimum(frame + rng.integers(0, 12, size=N), F - 1).astype(np.int32)  # some clips end within the steps
    return body_q, ref_pos, frame, clip_last


def _kernel(body_q, ref_pos, frame, clip_last, steps, first_col, width):
    obs = wp.full((N, width), 7.0, dtype=wp.float32, device="cpu")
    L.launch_lookahead(wp.array(body_q, dtype=wp.transform), wp.array(ref_pos, dtype=wp.vec3), wp.array(frame),
                       wp.array(clip_last), wp.array(np.asarray(steps, np.int32)), B, first_col, obs, device="cpu")
    return obs.numpy()


def test_the_kernel_equals_the_numpy_twin_and_writes_only_its_columns():
    body_q, ref_pos, frame, clip_last = _data()
    steps, first_col = [2, 5, 15], 11
    size = L.lookahead_size(B, len(steps))
    assert size == 3 * B * 3
    got = _kernel(body_q, ref_pos, frame, clip_last, steps, first_col, first_col + size + 4)
    want = L.lookahead_numpy(body_q, ref_pos, frame, clip_last, steps, B)
    np.testing.assert_allclose(got[:, first_col:first_col + size], want, atol=2e-5)
    assert np.all(got[:, :first_col] == 7.0) and np.all(got[:, first_col + size:] == 7.0)


def test_the_columns_are_the_later_frames_about_the_root_in_its_heading_frame():
    body_q, ref_pos, frame, clip_last = _data(seed=9)
    # a root turned by 90 degrees about +Z: heading-frame x is world y
    body_q[::B, 3:] = [0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)]
    got = L.lookahead_numpy(body_q, ref_pos, frame, clip_last, [4], B).reshape(N, 1, B, 3)
    for w in range(N):
        f = min(frame[w] + 4, clip_last[w])  # clamped to the clip's last frame
        d = ref_pos.reshape(F, B, 3)[f] - body_q[w * B, :3]
        np.testing.assert_allclose(got[w, 0], np.stack([d[:, 1], -d[:, 0], d[:, 2]], -1), atol=1e-5)


def test_a_buffer_too_small_is_refused():
    body_q, ref_pos, frame, clip_last = _data()
    try:
        _kernel(body_q, ref_pos, frame, clip_last, [2, 5], 10, 10 + L.lookahead_size(B, 2) - 1)
    except ValueError as err:
        assert "do not fit" in str(err)
    else:
        raise AssertionError("a buffer one column short was accepted")
