"""The per-world bookkeeping kernels of ``kernels/env_ops.py`` against numpy on random data."""

import numpy as np
import pytest
import warp as wp

from morph_warp.kernels import env_ops as K

wp.config.enable_backward = False
wp.config.log_level = wp.LOG_WARNING

DEV = "cpu"
N, H, F = 9, 5, 30  # worlds, hinges, library frames
COORDS, DOFS, HINGE_START = 7 + H, 6 + H, 7


def _unit(q):
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _i32(a):
    return wp.array(np.asarray(a, dtype=np.int32), dtype=wp.int32, device=DEV)


def _f32(a):
    return wp.array(np.asarray(a, dtype=np.float32), dtype=wp.float32, device=DEV)


def _ref_q(rng):
    """(F*COORDS,) float32: root position, unit xyzw quaternion, hinge angles."""
    q = np.concatenate([rng.normal(size=(F, 3)), _unit(rng.normal(size=(F, 4))), rng.uniform(-2.0, 2.0, size=(F, H))], -1)
    return q.astype(np.float32).reshape(-1)


def _frames(rng):
    """Frames and clip ends with some worlds at their clip's last frame."""
    clip_last = rng.integers(3, F, size=N)
    frame = clip_last - rng.integers(0, 3, size=N)
    frame[:3] = clip_last[:3]
    return frame.astype(np.int32), clip_last.astype(np.int32)


def test_velocity_targets_match_numpy():
    rng = np.random.default_rng(31)
    ref_qd = rng.normal(scale=5.0, size=F * DOFS).astype(np.float32)
    frame, clip_last = _frames(rng)
    sentinel = -7.0
    target = wp.full(N * DOFS, sentinel, dtype=wp.float32, device=DEV)
    wp.launch(K.velocity_targets_kernel, dim=(N, H), inputs=[_f32(ref_qd), _i32(frame), _i32(clip_last), DOFS, 6],
              outputs=[target], device=DEV)
    got = target.numpy().reshape(N, DOFS)
    np.testing.assert_array_equal(got[:, 6:], K.velocity_targets_numpy(ref_qd, frame, clip_last, DOFS, 6, H))
    assert np.all(got[:, :6] == sentinel), "the free root's DoFs must not be written"
    # the next frame's rates, held at the clip's last frame
    rows = ref_qd.reshape(F, DOFS)
    np.testing.assert_array_equal(got[:3, 6:], rows[clip_last[:3], 6:])
    inner = frame < clip_last
    np.testing.assert_array_equal(got[inner, 6:], rows[frame[inner] + 1, 6:])


@pytest.mark.parametrize("mode", [K.ACTION_ABSOLUTE, K.ACTION_RESIDUAL])
def test_apply_actions_matches_numpy(mode):
    rng = np.random.default_rng(10 + mode)
    actions = rng.uniform(-1.5, 1.5, size=(N, H)).astype(np.float32)  # outside [-1, 1] too: clamped
    actions[0, :] = [-1.0, 1.0, 0.0, -1.0, 1.0]
    ref_q = _ref_q(rng)
    frame, clip_last = _frames(rng)
    lower = rng.uniform(-1.5, -0.2, size=H).astype(np.float32)
    upper = rng.uniform(0.2, 1.5, size=H).astype(np.float32)
    scale = 0.4
    sentinel = -7.0
    target = wp.full(N * COORDS, sentinel, dtype=wp.float32, device=DEV)
    wp.launch(K.apply_actions_kernel, dim=(N, H),
              inputs=[wp.array(actions, dtype=wp.float32, device=DEV), _f32(ref_q), _i32(frame), _i32(clip_last),
                      _f32(lower), _f32(upper), COORDS, HINGE_START, mode, scale],
              outputs=[target], device=DEV)
    got = target.numpy().reshape(N, COORDS)
    expect = K.apply_actions_numpy(actions.astype(np.float64), ref_q.astype(np.float64), frame, clip_last,
                                   lower.astype(np.float64), upper.astype(np.float64), COORDS, HINGE_START, mode, scale)
    np.testing.assert_allclose(got[:, HINGE_START:], expect, rtol=1e-5, atol=1e-5)
    assert np.all(got[:, :HINGE_START] == sentinel), "root coordinates of the target must not be written"
    assert np.all(got[:, HINGE_START:] >= lower - 1e-6) and np.all(got[:, HINGE_START:] <= upper + 1e-6)
    if mode == K.ACTION_ABSOLUTE:
        # a = -1 / +1 reach the limits exactly, a = 0 the middle of the range
        np.testing.assert_allclose(got[0, HINGE_START:], [lower[0], upper[1], 0.5 * (lower[2] + upper[2]), lower[3], upper[4]],
                                   rtol=1e-6, atol=1e-6)
    else:
        # the reference row is the next frame, held at the clip's last frame
        rows = ref_q.reshape(F, COORDS)
        w = 0  # frame == clip_last
        np.testing.assert_allclose(got[w, HINGE_START:], np.clip(rows[clip_last[w], HINGE_START:] + scale * actions[w], lower, upper),
                                   rtol=1e-5, atol=1e-5)


def test_advance_frame_holds_at_clip_last():
    rng = np.random.default_rng(20)
    frame, clip_last = _frames(rng)
    fr = _i32(frame)
    cl = _i32(clip_last)
    expect = frame.copy()
    for _ in range(4):
        wp.launch(K.advance_frame_kernel, dim=N, inputs=[cl], outputs=[fr], device=DEV)
        expect = np.minimum(expect + 1, clip_last)
        np.testing.assert_array_equal(fr.numpy(), expect)
    np.testing.assert_array_equal(fr.numpy(), clip_last)  # every world reached its clip's end, and stays there
    np.testing.assert_array_equal(cl.numpy(), clip_last)


def test_assign_clips_matches_numpy():
    rng = np.random.default_rng(30)
    c_count = 6
    clip_length = rng.integers(2, 12, size=c_count).astype(np.int32)
    clip_start = np.concatenate([[0], np.cumsum(clip_length)[:-1]]).astype(np.int32)
    clips = rng.integers(0, c_count, size=N).astype(np.int32)
    world_clip = wp.full(N, -1, dtype=wp.int32, device=DEV)
    frame = wp.full(N, -1, dtype=wp.int32, device=DEV)
    clip_last = wp.full(N, -1, dtype=wp.int32, device=DEV)
    wp.launch(K.assign_clips_kernel, dim=N, inputs=[_i32(clips), _i32(clip_start), _i32(clip_length)],
              outputs=[world_clip, frame, clip_last], device=DEV)
    np.testing.assert_array_equal(world_clip.numpy(), clips)
    np.testing.assert_array_equal(frame.numpy(), clip_start[clips])
    np.testing.assert_array_equal(clip_last.numpy(), clip_start[clips] + clip_length[clips] - 1)


def test_combine_reward_matches_numpy():
    rng = np.random.default_rng(40)
    k_terms, energy_term, energy_clip, energy_grace = 6, 4, 0.5, 3
    terms = rng.normal(size=(N, k_terms)).astype(np.float32)
    terms[:, energy_term] = rng.uniform(-2.0, 0.0, size=N)  # some below -energy_clip, some above
    term_weights = rng.uniform(0.1, 1.0, size=k_terms).astype(np.float32)
    terminated = rng.integers(0, 2, size=N).astype(np.int32)
    truncated = rng.integers(0, 2, size=N).astype(np.int32)
    done_before = np.array([1, 0, 0, 0, 1, 0, 0, 1, 0], np.int32)
    length_before = np.array([5, 0, 2, 3, 0, 7, 1, 9, 4], np.int32)  # around energy_grace, with and without restart
    return_before = rng.uniform(0.0, 10.0, size=N).astype(np.float32)
    reward = wp.full(N, -99.0, dtype=wp.float32, device=DEV)
    done = _i32(done_before)
    ret = _f32(return_before)
    length = _i32(length_before)
    wp.launch(K.combine_reward_kernel, dim=N,
              inputs=[wp.array(terms, dtype=wp.float32, device=DEV), _f32(term_weights), _i32(terminated), _i32(truncated),
                      energy_term, energy_clip, energy_grace],
              outputs=[reward, done, ret, length], device=DEV)
    e_reward, e_done, e_ret, e_len = K.combine_reward_numpy(
        terms, term_weights.astype(np.float64), terminated, truncated, done_before, return_before.astype(np.float64),
        length_before, energy_term, energy_clip, energy_grace)
    np.testing.assert_allclose(reward.numpy(), e_reward, rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(done.numpy(), e_done)
    np.testing.assert_allclose(ret.numpy(), e_ret, rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(length.numpy(), e_len)
    # independent checks of the reference itself: restarts, the grace window and the energy clip
    assert np.array_equal(e_len, np.where(done_before != 0, 1, length_before + 1))
    w_grace = 1  # length 0 < grace: energy ignored
    np.testing.assert_allclose(e_reward[w_grace], np.delete(terms[w_grace], energy_term) @ np.delete(term_weights, energy_term), rtol=1e-5)
    w_on = 5  # length 7 >= grace: energy clipped below at -energy_clip
    np.testing.assert_allclose(
        e_reward[w_on],
        np.delete(terms[w_on], energy_term) @ np.delete(term_weights, energy_term)
        + term_weights[energy_term] * max(terms[w_on, energy_term], -energy_clip), rtol=1e-5)


def test_reset_worlds_matches_numpy_and_leaves_others():
    rng = np.random.default_rng(50)
    ref_q = _ref_q(rng)
    ref_qd = rng.normal(size=F * DOFS).astype(np.float32)
    ref_lift = (0.1 * rng.normal(size=F)).astype(np.float32)
    root_com = (0.1 * rng.normal(size=(N, 3))).astype(np.float32)
    frame = rng.integers(0, F, size=N).astype(np.int32)
    need = np.array([1, 0, 1, 1, 0, 0, 1, 0, 1], np.int32)
    q0 = rng.normal(size=N * COORDS).astype(np.float32)
    qd0 = rng.normal(size=N * DOFS).astype(np.float32)
    t0 = rng.normal(size=N * COORDS).astype(np.float32)
    joint_q, joint_qd, target = _f32(q0), _f32(qd0), _f32(t0)
    world_mask = wp.array(~need.astype(bool), dtype=wp.bool, device=DEV)  # stale values: must be overwritten
    art_mask = wp.array(~need.astype(bool), dtype=wp.bool, device=DEV)
    wp.launch(K.reset_worlds_kernel, dim=N,
              inputs=[_i32(need), _i32(frame), _f32(ref_q), _f32(ref_qd), _f32(ref_lift), wp.array(root_com, dtype=wp.vec3, device=DEV),
                      COORDS, DOFS],
              outputs=[joint_q, joint_qd, target, world_mask, art_mask], device=DEV)
    on = need != 0
    np.testing.assert_array_equal(world_mask.numpy(), on)
    np.testing.assert_array_equal(art_mask.numpy(), on)
    e_q, e_qd = K.reset_state_numpy(frame, ref_q, ref_qd, root_com.astype(np.float64), COORDS, DOFS, ref_lift)
    assert np.abs(e_q[:, 2] - ref_q.reshape(F, COORDS)[frame, 2]).max() > 0.01, "the lift is exercised"
    q, qd, t = joint_q.numpy().reshape(N, COORDS), joint_qd.numpy().reshape(N, DOFS), target.numpy().reshape(N, COORDS)
    np.testing.assert_allclose(q[on], e_q[on], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(t[on], e_q[on], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(qd[on], e_qd[on], rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(q[~on], q0.reshape(N, COORDS)[~on])
    np.testing.assert_array_equal(qd[~on], qd0.reshape(N, DOFS)[~on])
    np.testing.assert_array_equal(t[~on], t0.reshape(N, COORDS)[~on])
    # the reference's COM velocity: v_origin + omega x (R com), with R from an independent rotation matrix
    w = int(np.flatnonzero(on)[0])
    x, y, z, s = e_q[w, 3:7]
    rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - s * z), 2 * (x * z + s * y)],
                    [2 * (x * y + s * z), 1 - 2 * (x * x + z * z), 2 * (y * z - s * x)],
                    [2 * (x * z - s * y), 2 * (y * z + s * x), 1 - 2 * (x * x + y * y)]])
    row = ref_qd.reshape(F, DOFS)[frame[w]].astype(np.float64)
    np.testing.assert_allclose(e_qd[w, :3], row[:3] + np.cross(row[3:6], rot @ root_com[w]), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(e_qd[w, 3:], row[3:], rtol=0, atol=0)


def test_bump_seed_adds_one_per_launch():
    seed = _i32([41, 123])
    for _ in range(3):
        wp.launch(K.bump_seed_kernel, dim=1, outputs=[seed], device=DEV)
    np.testing.assert_array_equal(seed.numpy(), [44, 123])


def test_count_overflow_matches_numpy_and_clears_the_bits():
    rng = np.random.default_rng(7)
    bits = (rng.integers(0, 2, size=N) * rng.integers(1, 1 << 10, size=N)).astype(np.int32)
    bits[0], bits[1] = 0, 1 << 3
    steps = rng.integers(0, 5, size=N).astype(np.int32)
    b_arr, s_arr = _i32(bits), _i32(steps)
    wp.launch(K.count_overflow_kernel, dim=N, inputs=[], outputs=[b_arr, s_arr], device=DEV)
    want_bits, want_steps = K.count_overflow_numpy(bits, steps)
    np.testing.assert_array_equal(b_arr.numpy(), want_bits)
    np.testing.assert_array_equal(s_arr.numpy(), want_steps)
    assert want_steps[0] == steps[0] and want_steps[1] == steps[1] + 1 and not want_bits.any()


def test_gather_overflow_matches_numpy():
    rng = np.random.default_rng(8)
    bits = rng.integers(0, 1 << 10, size=N).astype(np.int32)
    gathered = rng.integers(0, 1 << 10, size=N).astype(np.int32)
    out = _i32(gathered)
    wp.launch(K.gather_overflow_kernel, dim=N, inputs=[_i32(bits)], outputs=[out], device=DEV)
    np.testing.assert_array_equal(out.numpy(), K.gather_overflow_numpy(bits, gathered))
