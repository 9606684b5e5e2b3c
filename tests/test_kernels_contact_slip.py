"""The contact-slip term kernel against its numpy twin on random data, and against hand-computed values."""

import numpy as np
import pytest
import warp as wp

from morph_warp.kernels import contact_slip as K
from morph_warp.kernels.shape_height import warp_shapes
from morph_warp.motion.body_shapes import smpl_body_shapes

wp.config.log_level = wp.LOG_WARNING
B, N = 24, 16
FLOOR = 0.0025


@pytest.fixture(scope="module")
def shapes():
    return smpl_body_shapes()


def _launch(shapes, body_q, body_qd, body_com, k_slip=5.0, columns=6, column=5, stance=None, frame=None):
    terms = wp.full((body_q.shape[0] // B, columns), 7.0, dtype=wp.float32)
    gate = {}
    if stance is not None:
        gate = dict(gate=K.GATE_REFERENCE, stance=wp.array(stance.astype(np.int32), dtype=wp.int32),
                    frame=wp.array(frame.astype(np.int32), dtype=wp.int32))
    K.launch_contact_slip(wp.array(body_q.astype(np.float32), dtype=wp.transform), wp.array(body_qd.astype(np.float32), dtype=wp.spatial_vector),
                          wp.array(body_com.astype(np.float32), dtype=wp.vec3), B, warp_shapes(shapes), FLOOR, k_slip, terms, column,
                          **gate)
    return terms.numpy()


def _random_state(rng, n):
    pos = np.column_stack([rng.uniform(-1, 1, n * B), rng.uniform(-1, 1, n * B), rng.uniform(-0.02, 0.12, n * B)])
    rot = rng.normal(size=(n * B, 4))
    rot /= np.linalg.norm(rot, axis=-1, keepdims=True)
    body_q = np.concatenate([pos, rot], -1)
    body_qd = rng.normal(scale=0.5, size=(n * B, 6))
    body_com = rng.normal(scale=0.03, size=(n * B, 3))
    return body_q, body_qd, body_com


def test_kernel_matches_numpy_on_random_states(shapes):
    rng = np.random.default_rng(0)
    body_q, body_qd, body_com = _random_state(rng, N)
    body_q[2 * B:3 * B, 2] = 5.0        # world 2 in the air: no foot touches, the term is 1
    body_qd[3 * B + 7, 0] = np.nan      # world 3's left ankle has a non-finite velocity: 0
    got = _launch(shapes, body_q, body_qd, body_com)
    want = K.contact_slip_numpy(body_q.astype(np.float32), body_qd.astype(np.float32), body_com.astype(np.float32), B, shapes, FLOOR, 5.0)
    np.testing.assert_allclose(got[:, 5], want, rtol=1e-4, atol=1e-5)
    assert (got[:, :5] == 7.0).all(), "only the named column is written"
    assert got[2, 5] == 1.0 and got[3, 5] == 0.0
    informative = (want > 0) & (want < 1)
    assert informative.sum() >= N // 2, "the random states should touch the floor in most worlds"


def _flat_foot_state(shapes, velocity, angular):
    """One world: every body high up except the left foot box, resting flat on the floor (identity rotations)."""
    foot = int(shapes.foot[0])
    body = int(shapes.body[foot])
    body_q = np.zeros((B, 7))
    body_q[:, 2] = 5.0
    body_q[:, 6] = 1.0
    half_z = float(shapes.size[foot][2])
    body_q[body, :3] = [0.3, -0.2, FLOOR + half_z - float(shapes.pos[foot][2]) - 0.001]
    body_qd = np.zeros((B, 6))
    body_qd[body] = [*velocity, *angular]
    return body_q, body_qd, np.zeros((B, 3)), body


def test_a_flat_foot_sliding_at_known_speed(shapes):
    assert (np.asarray(shapes.quat)[shapes.foot] == [0, 0, 0, 1]).all(), "the test assumes unrotated foot boxes"
    body_q, body_qd, body_com, _ = _flat_foot_state(shapes, (0.12, -0.16, 0.3), (0.0, 0.0, 0.0))
    got = _launch(shapes, body_q, body_qd, body_com, k_slip=5.0)
    np.testing.assert_allclose(got[0, 5], np.exp(-5.0 * 0.2), rtol=1e-5)  # |(0.12, -0.16)| = 0.2 m/s; vertical speed ignored


def test_a_foot_turning_about_its_lowest_point_does_not_slip(shapes):
    """Spinning about the vertical through the contact point moves the material point there by nothing: only the
    offset of the point from the centre of mass matters (v_p = v_com + w x (p - c))."""
    body_q, body_qd, body_com, body = _flat_foot_state(shapes, (0.0, 0.0, 0.0), (0.0, 0.0, 2.0))
    p = K.shape_lowest_points(shapes, body_q[None])[0, int(shapes.foot[0])]
    r = p - body_q[body, :3]                            # the centre of mass is the body origin here
    body_qd[body, :3] = -np.cross(body_qd[body, 3:], r)  # the COM velocity that keeps p still
    got = _launch(shapes, body_q, body_qd, body_com)
    np.testing.assert_allclose(got[0, 5], 1.0, atol=1e-5)
    body_qd[body, :3] = 0.0                             # the same spin about the COM slides p at |w| |r.xy|
    got = _launch(shapes, body_q, body_qd, body_com)
    np.testing.assert_allclose(got[0, 5], np.exp(-5.0 * 2.0 * np.linalg.norm(r[:2])), rtol=1e-4)


def test_launcher_rejects_a_missing_column(shapes):
    body_q, body_qd, body_com, _ = _flat_foot_state(shapes, (0, 0, 0), (0, 0, 0))
    with pytest.raises(ValueError, match="column"):
        _launch(shapes, body_q, body_qd, body_com, columns=5, column=5)


def test_reference_gate_matches_numpy_on_random_states(shapes):
    """The reference gate counts the shapes the stance table marks at each world's frame, touching or not."""
    rng = np.random.default_rng(1)
    body_q, body_qd, body_com = _random_state(rng, N)
    stance = rng.integers(0, 2, size=(7, 4))
    stance[0] = 0                        # frame 0: the reference stands on nothing, the term is 1
    frame = rng.integers(1, 7, size=N)
    frame[:2] = 0
    body_qd[3 * B + 7, 0] = np.nan       # world 3's left ankle has a non-finite velocity: 0
    got = _launch(shapes, body_q, body_qd, body_com, stance=stance, frame=frame)
    want = K.contact_slip_numpy(body_q.astype(np.float32), body_qd.astype(np.float32), body_com.astype(np.float32), B, shapes,
                                FLOOR, 5.0, stance=stance[frame])
    np.testing.assert_allclose(got[:, 5], want, rtol=1e-4, atol=1e-5)
    assert (got[:2, 5] == 1.0).all() and got[3, 5] == 0.0
    contact = _launch(shapes, body_q, body_qd, body_com)[:, 5]
    assert not np.allclose(got[:, 5], contact), "the gates count different shapes on these states"


def test_reference_gate_counts_a_foot_in_the_air_where_the_reference_stands(shapes):
    body_q, body_qd, body_com, _ = _flat_foot_state(shapes, (0.12, -0.16, 0.0), (0.0, 0.0, 0.0))
    body_q[:, 2] += 0.3                  # the sliding foot box is 30 cm up: the contact gate sees no foot
    np.testing.assert_allclose(_launch(shapes, body_q, body_qd, body_com)[0, 5], 1.0)
    stance = np.array([[1, 0, 0, 0], [0, 1, 1, 1]])
    got = _launch(shapes, body_q, body_qd, body_com, stance=stance, frame=np.array([0]))
    np.testing.assert_allclose(got[0, 5], np.exp(-5.0 * 0.2), rtol=1e-5)
    got = _launch(shapes, body_q, body_qd, body_com, stance=stance, frame=np.array([1]))
    np.testing.assert_allclose(got[0, 5], 1.0, atol=1e-6)   # the other three shapes are still


def test_launcher_rejects_a_reference_gate_without_its_table(shapes):
    body_q, body_qd, body_com, _ = _flat_foot_state(shapes, (0, 0, 0), (0, 0, 0))
    terms = wp.zeros((1, 6), dtype=wp.float32)
    args = (wp.array(body_q.astype(np.float32), dtype=wp.transform), wp.array(body_qd.astype(np.float32), dtype=wp.spatial_vector),
            wp.array(body_com.astype(np.float32), dtype=wp.vec3), B, warp_shapes(shapes), FLOOR, 5.0, terms, 5)
    with pytest.raises(ValueError, match="stance and frame"):
        K.launch_contact_slip(*args, gate=K.GATE_REFERENCE)
    with pytest.raises(ValueError, match="stance must be"):
        K.launch_contact_slip(*args, gate=K.GATE_REFERENCE, stance=wp.zeros((3, 2), dtype=wp.int32), frame=wp.zeros(1, dtype=wp.int32))


def test_reference_foot_stance_marks_feet_within_the_height(shapes):
    """The rest pose (identity rotations) lifted so that its soles stand at 0, 1.5 and 5 cm: stance within 2 cm,
    from the foot heights of the Warp shape-height kernel (as the env builds the table)."""
    from morph_warp.kernels.shape_height import shape_height
    from morph_warp.motion import quat
    from morph_warp.motion.kinematics import forward_kinematics

    rot, pos = forward_kinematics(quat.identity((1, B)), np.zeros((1, 3)))
    body_q = np.repeat(np.concatenate([pos, rot], -1), 3, axis=0)
    base = -K.shape_lowest_points(shapes, body_q[:1])[0, np.asarray(shapes.foot), 2].min()
    body_q[..., 2] += base + np.array([0.0, 0.015, 0.05])[:, None]
    heights = shape_height(shapes, body_q)[1][..., 2]
    stance = K.reference_foot_stance(heights, height_m=0.02)
    assert stance.dtype == np.int32 and stance.shape == (3, 4)
    np.testing.assert_array_equal(stance, [[1, 1, 1, 1], [1, 1, 1, 1], [0, 0, 0, 0]])  # the soles share one plane
    with pytest.raises(ValueError, match="> 0"):
        K.reference_foot_stance(heights, height_m=0.0)
    with pytest.raises(ValueError, match=r"\(F, 4\)"):
        K.reference_foot_stance(heights[:, :3])
