"""Local joint rotations <-> Newton joint coordinates of the SMPL humanoid."""

import itertools

import numpy as np
import pytest

from morph_warp.motion import quat
from morph_warp.motion.kinematics import forward_kinematics
from morph_warp.motion.skeleton import smpl_skeleton
from morph_warp.motion import joint_coords as jc


def _quat_close(a, b):
    """Geodesic angle between quaternion arrays (sign-insensitive), radians."""
    return quat.angle_between(a, b)


@pytest.mark.parametrize("order", list(itertools.permutations(range(3))))
def test_euler_is_intrinsic_chain(order):
    rng = np.random.default_rng(1)
    ang = rng.uniform([-3.0, -1.5, -3.0], [3.0, 1.5, 3.0], size=(200, 3))
    q = jc.euler_to_quat(ang, order)
    # R = R_i(a) R_j(b) R_k(c) as a product of matrices
    eye = np.eye(3)
    expect = np.einsum(
        "tab,tbc,tcd->tad",
        *(quat.to_matrix(quat.from_axis_angle(eye[order[n]] * ang[:, n : n + 1])) for n in range(3)),
    )
    np.testing.assert_allclose(quat.to_matrix(q), expect, atol=1e-12)
    np.testing.assert_allclose(jc.quat_to_euler(q, order), ang, atol=1e-10)


@pytest.mark.parametrize("order", [(0, 1, 2), (2, 0, 1), (1, 0, 2)])
def test_gimbal_lock_keeps_the_rotation(order):
    rng = np.random.default_rng(2)
    ang = rng.uniform(-3.0, 3.0, size=(100, 3))
    ang[:, 1] = np.where(rng.random(100) < 0.5, -np.pi / 2, np.pi / 2)
    q = jc.euler_to_quat(ang, order)
    back = jc.euler_to_quat(jc.quat_to_euler(q, order), order)
    assert _quat_close(q, back).max() < 1e-6


def test_round_trip_rotations_away_from_gimbal_lock():
    rng = np.random.default_rng(3)
    t = 64
    rotations = quat.random((t, 24), rng)
    axes = jc.default_hinge_axes()
    # keep the middle angle of every hinge chain away from +-90 degrees
    for j in range(1, 24):
        mid = jc.quat_to_euler(rotations[:, j], tuple(axes[j]))[:, 1]
        bad = np.abs(mid) > np.deg2rad(80)
        while np.any(bad):
            rotations[bad, j] = quat.random((int(bad.sum()),), rng)
            mid = jc.quat_to_euler(rotations[:, j], tuple(axes[j]))[:, 1]
            bad = np.abs(mid) > np.deg2rad(80)
    root = rng.normal(size=(t, 3))
    q = jc.local_rotations_to_joint_q(rotations, root)
    assert q.shape == (t, jc.JOINT_COORD_COUNT) == (t, 76)
    back, root_back = jc.joint_q_to_local_rotations(q)
    assert _quat_close(rotations, back).max() < 1e-6
    np.testing.assert_allclose(root_back, root, atol=0)
    np.testing.assert_allclose(jc.local_rotations_to_joint_q(back, root_back), q, atol=1e-9)


def test_shoulders_are_regular_with_the_arms_down():
    """The hinge chain of the shoulders (z, x, y) is regular in the arms-down pose (x, y, z is not)."""
    axes = jc.default_hinge_axes()
    names = smpl_skeleton().names
    rotations = np.tile([0.0, 0.0, 0.0, 1.0], (1, 24, 1))
    # arms hanging down: +90 degrees about y for the left arm (+x -> -z), -90 for the right
    rotations[0, names.index("left_shoulder")] = quat.from_axis_angle([0.0, np.pi / 2, 0.0])
    rotations[0, names.index("right_shoulder")] = quat.from_axis_angle([0.0, -np.pi / 2, 0.0])
    q = jc.local_rotations_to_joint_q(rotations, np.zeros((1, 3)))
    for side, sign in (("left", 1.0), ("right", -1.0)):
        j = names.index(f"{side}_shoulder")
        assert tuple(axes[j]) == (2, 0, 1)
        angles = q[0, 7 + 3 * (j - 1) : 7 + 3 * j]
        np.testing.assert_allclose(angles, [0.0, 0.0, sign * np.pi / 2], atol=1e-12)
        # the x, y, z order would sit exactly on its singularity here
        assert abs(abs(jc.quat_to_euler(rotations[0, j], (0, 1, 2))[1]) - np.pi / 2) < 1e-6


def test_shape_errors():
    with pytest.raises(ValueError, match="rotations"):
        jc.local_rotations_to_joint_q(np.zeros((2, 22, 4)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="root_translation"):
        jc.local_rotations_to_joint_q(np.zeros((2, 24, 4)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="joint_q"):
        jc.joint_q_to_local_rotations(np.zeros((2, 75)))
    bad = jc.default_hinge_axes()
    bad[5] = (0, 0, 1)
    with pytest.raises(ValueError, match="permutation"):
        jc.joint_q_to_local_rotations(np.zeros((1, 76)), bad)


def test_newton_fk_matches_numpy_fk():
    """Newton's eval_fk of random joint_q equals our FK of joint_q_to_local_rotations (bodies in SMPL order)."""
    wp = pytest.importorskip("warp")
    wp.config.enable_backward = False
    newton = pytest.importorskip("newton")
    from morph_warp.sim.humanoid import add_smpl_humanoid

    builder = newton.ModelBuilder()
    layout = add_smpl_humanoid(builder)
    model = builder.finalize(device="cpu")
    rng = np.random.default_rng(4)
    t = 16
    q = np.empty((t, 76))
    q[:, :3] = rng.normal(size=(t, 3))
    q[:, 3:7] = quat.random((t,), rng)
    q[:, 7:] = rng.uniform(-np.pi, np.pi, size=(t, 69))
    q[:, 7 + 1 :: 3] = rng.uniform(-1.4, 1.4, size=(t, 23))  # middle angles inside their principal range
    state = model.state()
    rotations, root = jc.joint_q_to_local_rotations(q)
    g, p = forward_kinematics(rotations, root, smpl_skeleton())
    for i in range(t):
        joint_q = wp.array(q[i].astype(np.float32), dtype=float, device="cpu")
        joint_qd = wp.zeros(model.joint_dof_count, dtype=float, device="cpu")
        newton.eval_fk(model, joint_q, joint_qd, state)
        body_q = state.body_q.numpy().reshape(24, 7)
        np.testing.assert_allclose(body_q[:, :3], p[i], atol=1e-5)
        assert _quat_close(body_q[:, 3:], g[i]).max() < 1e-5
    assert layout.body_names == smpl_skeleton().names


def test_other_euler_branch_is_the_same_rotation_and_fits_a_deep_knee_bend():
    rng = np.random.default_rng(8)
    limits = jc.default_hinge_limits()
    axes = jc.default_hinge_axes()
    assert limits.shape == (23, 3, 2) and (limits[..., 0] <= limits[..., 1]).all()
    for j in (1, 4, 16):  # hip, knee, shoulder (z, x, y order)
        order = tuple(axes[j])
        angles = rng.uniform(-np.pi, np.pi, size=(200, 1, 3)) * [1.0, 0.5, 1.0]
        picked = jc.select_hinge_branch(angles, limits[j - 1:j])
        q0, q1 = jc.euler_to_quat(angles, order), jc.euler_to_quat(picked, order)
        np.testing.assert_allclose(np.abs((q0 * q1).sum(-1)), 1.0, atol=1e-9)  # same rotation, up to sign
        assert (picked >= -np.pi).all() and (picked < np.pi).all()
    # a knee bent 120 degrees about its flexion axis: the principal triple (|b| <= 90 deg) is outside the limits
    knee = jc.default_hinge_axes()[4]
    assert (limits[3, :, 1] > 2.0).sum() == 1, "the knee has one wide hinge"
    wide = int(np.argmax(limits[3, :, 1]))
    bend = np.zeros(3)
    bend[wide] = np.radians(120.0)
    rot = jc.euler_to_quat(bend, tuple(knee))
    principal = jc.quat_to_euler(rot, tuple(knee))
    chosen = jc.select_hinge_branch(principal[None], limits[3:4])[0]
    np.testing.assert_allclose(chosen, bend, atol=1e-9)
    if wide == 1:
        assert np.abs(principal - bend).max() > 1.0, "the principal branch is the other one"
