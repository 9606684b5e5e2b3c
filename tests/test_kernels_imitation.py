"""The fused imitation kernels against their numpy twins on random data."""

import numpy as np
import pytest
import warp as wp

from morph_warp.kernels import imitation as K

wp.config.enable_backward = False
wp.config.log_level = wp.LOG_WARNING

N, B, F = 7, 24, 40
CPW, DPW, HC, HD = 7 + 69, 6 + 69, 7, 6


def _unit(q):
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(3)
    body_q = np.concatenate([rng.normal(size=(N * B, 3)), _unit(rng.normal(size=(N * B, 4)))], -1).astype(np.float32)
    body_qd = rng.normal(size=(N * B, 6)).astype(np.float32)
    body_com = (0.05 * rng.normal(size=(N * B, 3))).astype(np.float32)
    ref = (
        rng.normal(size=(F * B, 3)).astype(np.float32) * 0.3 + body_q[:B, :3].mean(0),
        _unit(rng.normal(size=(F * B, 4))).astype(np.float32),
        rng.normal(size=(F * B, 3)).astype(np.float32),
        rng.normal(size=(F * B, 3)).astype(np.float32),
    )
    frame = rng.integers(0, F - 1, size=N).astype(np.int32)
    clip_last = np.minimum(frame + rng.integers(0, 3, size=N), F - 1).astype(np.int32)
    joints = tuple(rng.normal(size=s).astype(np.float32) for s in ((N * CPW,), (N * DPW,), (N * CPW,), (N * DPW,)))
    ke = rng.uniform(100, 1000, size=N * DPW).astype(np.float32)
    kd = (ke / 10).astype(np.float32)
    return dict(body_q=body_q, body_qd=body_qd, body_com=body_com, ref=ref, frame=frame, clip_last=clip_last,
                joints=joints, ke=ke, kd=kd)


def _wp(d):
    return dict(
        body_q=wp.array(d["body_q"], dtype=wp.transform),
        body_qd=wp.array(d["body_qd"], dtype=wp.spatial_vector),
        body_com=wp.array(d["body_com"], dtype=wp.vec3),
        ref=(wp.array(d["ref"][0], dtype=wp.vec3), wp.array(d["ref"][1], dtype=wp.quat),
             wp.array(d["ref"][2], dtype=wp.vec3), wp.array(d["ref"][3], dtype=wp.vec3)),
        frame=wp.array(d["frame"], dtype=wp.int32),
        clip_last=wp.array(d["clip_last"], dtype=wp.int32),
    )


@pytest.mark.parametrize("version", K.OBSERVATION_VERSIONS)
def test_observation_matches_numpy(data, version):
    a = _wp(data)
    obs = wp.zeros((N, K.observation_size(B)), dtype=wp.float32)
    K.launch_observation(a["body_q"], a["body_qd"], a["body_com"], a["ref"], a["frame"], a["clip_last"], B, obs, version=version)
    expect = K.observation_numpy(data["body_q"], data["body_qd"], data["body_com"], data["ref"], data["frame"], data["clip_last"], B,
                                 version=version)
    np.testing.assert_allclose(obs.numpy(), expect, rtol=1e-4, atol=1e-4)


def test_observation_version_1_reads_the_angular_velocity_one_frame_early(data):
    """Version 1 (policies trained before the fix) differs from version 2 in the d_angvel block alone."""
    a = _wp(data)
    obs = {v: wp.zeros((N, K.observation_size(B)), dtype=wp.float32) for v in (1, 2)}
    for v, out in obs.items():
        K.launch_observation(a["body_q"], a["body_qd"], a["body_com"], a["ref"], a["frame"], a["clip_last"], B, out, version=v)
    diff = np.abs(obs[1].numpy() - obs[2].numpy()).max(axis=0) > 1e-6
    block = np.zeros_like(diff)
    block[1 + B * 21:1 + B * 24] = True
    assert diff[block].any() and not diff[~block].any()
    with pytest.raises(ValueError, match="observation version"):
        K.launch_observation(a["body_q"], a["body_qd"], a["body_com"], a["ref"], a["frame"], a["clip_last"], B, obs[1], version=3)



def test_every_reference_block_reads_the_next_frame(data):
    """The reference blocks of the observation (rot, pos, d_rot, d_pos, d_vel, d_angvel) all come from frame
    l+1 (clipped at the clip's last frame), the frame the PD targets aim at and the reward compares with.
    Changing any one reference array at frame l only leaves the observation unchanged; at l+1 it changes
    exactly that array's blocks."""
    a = _wp(data)
    B6, B3 = 6 * B, 3 * B
    starts = [1, 1 + B6, 1 + B * 9, 1 + B * 15, 1 + B * 18, 1 + B * 21, 1 + B * 24]
    blocks_of = {0: (1, 3), 1: (0, 2), 2: (4,), 3: (5,)}  # ref array -> observation blocks that read it

    def observe(ref):
        obs = wp.zeros((N, K.observation_size(B)), dtype=wp.float32)
        arrays = (wp.array(ref[0], dtype=wp.vec3), wp.array(ref[1], dtype=wp.quat),
                  wp.array(ref[2], dtype=wp.vec3), wp.array(ref[3], dtype=wp.vec3))
        K.launch_observation(a["body_q"], a["body_qd"], a["body_com"], arrays, a["frame"], a["clip_last"], B, obs)
        return obs.numpy()

    base = observe(data["ref"])
    w = int(np.flatnonzero(data["clip_last"] > data["frame"])[0])  # a world whose next frame is inside its clip
    for k, blocks in blocks_of.items():
        for f, changes in ((data["frame"][w], False), (data["frame"][w] + 1, True)):
            ref = [r.copy() for r in data["ref"]]
            rows = ref[k].reshape(F, B, -1)
            rows[f] = _unit(rows[f] + 0.5) if k == 1 else rows[f] + 0.5
            diff = np.abs(observe(ref)[w] - base[w]) > 1e-6
            changed = [i for i in range(6) if diff[starts[i]:starts[i + 1]].any()]
            assert changed == (sorted(blocks) if changes else []), (k, f, changed)


def test_reward_matches_numpy(data):
    a = _wp(data)
    gains = (0.3, 100.0, 0.1, 0.1)  # k_rot, k_pos, k_vel, k_angvel (k_rot small so the random data gives non-zero values)
    out = (wp.zeros((N, 5), dtype=wp.float32), wp.zeros(N, dtype=wp.float32), wp.zeros(N, dtype=wp.int32), wp.zeros(N, dtype=wp.int32))
    joints = tuple(wp.array(j) for j in data["joints"])
    K.launch_reward(a["body_q"], a["body_qd"], a["body_com"], joints, a["ref"], a["frame"], a["clip_last"], B,
                    (CPW, DPW, HC, HD), (wp.array(data["ke"]), wp.array(data["kd"]), *gains), 1.0, out)
    terms, mpjpe, term, trunc = K.reward_numpy(
        data["body_q"], data["body_qd"], data["body_com"], data["joints"], data["ref"], data["frame"], data["clip_last"], B,
        (CPW, DPW, HC, HD), (data["ke"], data["kd"], *gains), 1.0)
    np.testing.assert_allclose(out[0].numpy(), terms, rtol=2e-4, atol=1e-5)
    np.testing.assert_allclose(out[1].numpy(), mpjpe, rtol=1e-5)
    np.testing.assert_array_equal(out[2].numpy(), term)
    np.testing.assert_array_equal(out[3].numpy(), trunc)


def test_launcher_rejects_wrong_shapes(data):
    a = _wp(data)
    obs = wp.zeros((N, 5), dtype=wp.float32)
    with pytest.raises(ValueError, match="obs"):
        K.launch_observation(a["body_q"], a["body_qd"], a["body_com"], a["ref"], a["frame"], a["clip_last"], B, obs)


def test_reward_terminates_exploded_worlds_like_numpy(data):
    """Worlds with a body above the speed or spin limit are terminated with zero terms; the others are untouched."""
    d = dict(data)
    body_qd = data["body_qd"].copy().reshape(N, B, 6)
    body_qd[1, 5, :3] = [80.0, 0.0, 0.0]  # 80 m/s linear (the com term adds under 1 m/s here)
    body_qd[4, 17, 3:] = [0.0, 250.0, 0.0]  # 250 rad/s spin
    d["body_qd"] = body_qd.reshape(N * B, 6)
    a = _wp(d)
    a["body_qd"] = wp.array(d["body_qd"], dtype=wp.spatial_vector)
    gains = (0.3, 100.0, 0.1, 0.1)
    out = (wp.zeros((N, 5), dtype=wp.float32), wp.zeros(N, dtype=wp.float32), wp.zeros(N, dtype=wp.int32), wp.zeros(N, dtype=wp.int32))
    joints = tuple(wp.array(j) for j in data["joints"])
    K.launch_reward(a["body_q"], a["body_qd"], a["body_com"], joints, a["ref"], a["frame"], a["clip_last"], B,
                    (CPW, DPW, HC, HD), (wp.array(data["ke"]), wp.array(data["kd"]), *gains), 10.0, out,
                    max_speed=50.0, max_angvel=200.0)
    terms, mpjpe, term, trunc = K.reward_numpy(
        d["body_q"], d["body_qd"], d["body_com"], data["joints"], d["ref"], d["frame"], d["clip_last"], B,
        (CPW, DPW, HC, HD), (data["ke"], data["kd"], *gains), 10.0, max_speed=50.0, max_angvel=200.0)
    np.testing.assert_allclose(out[0].numpy(), terms, rtol=2e-4, atol=1e-5)
    np.testing.assert_allclose(out[1].numpy(), mpjpe, rtol=1e-5)
    np.testing.assert_array_equal(out[2].numpy(), term)
    np.testing.assert_array_equal(out[3].numpy(), trunc)
    assert term[1] == 1 and term[4] == 1 and (terms[[1, 4]] == 0).all() and mpjpe[1] == mpjpe[4] == 20.0
    others = [0, 2, 3, 5, 6]
    assert (term[others] == 0).all(), "max_mpjpe 10 m: no other world terminates"


def test_reward_zeroes_every_column_of_an_exploded_world(data):
    """Columns past the fifth (other kernels' terms, written before this one) are kept, except in failed worlds."""
    a = _wp(data)
    body_qd = data["body_qd"].copy().reshape(N, B, 6)
    body_qd[2, 3, :3] = [80.0, 0.0, 0.0]
    a["body_qd"] = wp.array(body_qd.reshape(N * B, 6), dtype=wp.spatial_vector)
    terms = wp.full((N, 6), 7.0, dtype=wp.float32)
    out = (terms, wp.zeros(N, dtype=wp.float32), wp.zeros(N, dtype=wp.int32), wp.zeros(N, dtype=wp.int32))
    K.launch_reward(a["body_q"], a["body_qd"], a["body_com"], tuple(wp.array(j) for j in data["joints"]), a["ref"], a["frame"],
                    a["clip_last"], B, (CPW, DPW, HC, HD), (wp.array(data["ke"]), wp.array(data["kd"]), 0.3, 100.0, 0.1, 0.1), 10.0,
                    out, max_speed=50.0)
    t = terms.numpy()
    assert (t[2] == 0).all()
    assert (np.delete(t, 2, 0)[:, 5] == 7.0).all()


def test_reward_terminates_on_the_worst_body_like_numpy(data):
    """With ``max_body_error`` a world is terminated when any one body is farther than it from its reference,
    although its mean error (MPJPE) is under ``max_mpjpe``; terms and MPJPE are unchanged."""
    a = _wp(data)
    gains = (0.3, 100.0, 0.1, 0.1)
    joints = tuple(wp.array(j) for j in data["joints"])
    body_error = np.linalg.norm(
        np.asarray(data["ref"][0]).reshape(F, B, 3)[data["frame"]] - data["body_q"].reshape(N, B, 7)[..., :3], axis=-1)
    limit = float(np.median(body_error.max(-1)))  # about half of the worlds have a body beyond it
    results = []
    for bound in (1.0e30, limit):
        out = (wp.zeros((N, 5), dtype=wp.float32), wp.zeros(N, dtype=wp.float32), wp.zeros(N, dtype=wp.int32), wp.zeros(N, dtype=wp.int32))
        K.launch_reward(a["body_q"], a["body_qd"], a["body_com"], joints, a["ref"], a["frame"], a["clip_last"], B,
                        (CPW, DPW, HC, HD), (wp.array(data["ke"]), wp.array(data["kd"]), *gains), 10.0, out,
                        max_body_error=bound)
        expect = K.reward_numpy(data["body_q"], data["body_qd"], data["body_com"], data["joints"], data["ref"], data["frame"],
                                data["clip_last"], B, (CPW, DPW, HC, HD), (data["ke"], data["kd"], *gains), 10.0,
                                max_body_error=bound)
        np.testing.assert_allclose(out[0].numpy(), expect[0], rtol=2e-4, atol=1e-5)
        np.testing.assert_allclose(out[1].numpy(), expect[1], rtol=1e-5)
        np.testing.assert_array_equal(out[2].numpy(), expect[2])
        np.testing.assert_array_equal(out[3].numpy(), expect[3])
        results.append(out[2].numpy())
    off, on = results
    assert not off.any(), "max_mpjpe 10 m and no body bound: nothing terminates"
    np.testing.assert_array_equal(on, (body_error.max(-1) > limit).astype(np.int32))
    assert 0 < on.sum() < N


def test_reward_judges_about_the_root_like_numpy(data):
    """With ``max_root_drift`` the mean error is judged about the root: a world shifted bodily by 0.6 m is ended by the
    global rule but not about the root while the shift is under the drift bound, and ended once it is above it;
    terms and MPJPE stay the global ones. The kernel matches numpy in every case."""
    gains = (0.3, 100.0, 0.1, 0.1)
    joints = tuple(wp.array(j) for j in data["joints"])
    ref_pos = np.asarray(data["ref"][0]).reshape(F, B, 3)
    body_q = data["body_q"].copy().reshape(N, B, 7)
    body_q[..., :3] = ref_pos[data["frame"]] + 0.01  # every world close to its reference (1.7 cm per body)
    body_q[2, :, :3] += np.array([0.6, 0.0, 0.0])  # world 2: the whole body 0.6 m off, the pose exact
    body_q[5, 7, :3] += np.array([0.0, 0.0, 3.0])  # world 5: one body 3 m off its place about the root
    d = dict(data, body_q=body_q.reshape(N * B, 7))
    a = _wp(d)
    results = {}
    for drift in (0.0, 1.0, 0.5):
        out = (wp.zeros((N, 5), dtype=wp.float32), wp.zeros(N, dtype=wp.float32), wp.zeros(N, dtype=wp.int32), wp.zeros(N, dtype=wp.int32))
        K.launch_reward(a["body_q"], a["body_qd"], a["body_com"], joints, a["ref"], a["frame"], a["clip_last"], B,
                        (CPW, DPW, HC, HD), (wp.array(data["ke"]), wp.array(data["kd"]), *gains), 0.1, out, max_root_drift=drift)
        expect = K.reward_numpy(d["body_q"], d["body_qd"], d["body_com"], data["joints"], d["ref"], d["frame"], d["clip_last"], B,
                                (CPW, DPW, HC, HD), (data["ke"], data["kd"], *gains), 0.1, max_root_drift=drift)
        np.testing.assert_allclose(out[0].numpy(), expect[0], rtol=2e-4, atol=1e-5)
        np.testing.assert_allclose(out[1].numpy(), expect[1], rtol=1e-5)
        np.testing.assert_array_equal(out[2].numpy(), expect[2])
        np.testing.assert_array_equal(out[3].numpy(), expect[3])
        results[drift] = (out[1].numpy(), out[2].numpy())
    (m_global, t_global), (m_root, t_root), (_, t_tight) = results[0.0], results[1.0], results[0.5]
    np.testing.assert_array_equal(m_global, m_root)  # the MPJPE written is the global one
    assert t_global[2] == 1 and t_root[2] == 0 and t_tight[2] == 1  # 0.6 m of drift: global ends it, 1 m bound not, 0.5 m does
    assert t_global[5] == 1 and t_root[5] == 1  # 3 m / 24 bodies = 0.125 m > 0.1 about the root as well as globally
    others = [0, 1, 3, 4, 6]
    assert not t_global[others].any() and not t_root[others].any() and not t_tight[others].any()
