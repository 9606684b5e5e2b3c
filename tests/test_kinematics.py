import numpy as np
import pytest

from morph_warp.motion import quat
from morph_warp.motion.kinematics import forward_kinematics, inverse_kinematics, pose_bodies
from morph_warp.motion.motion import Motion
from morph_warp.motion.skeleton import smpl_skeleton


@pytest.fixture(scope="module")
def random_pose():
    rng = np.random.default_rng(1)
    t = 64
    rot = quat.random((t, 24), rng, max_angle=2.0)
    root = rng.normal(size=(t, 3))
    return rot, root


def test_fk_rest_pose_matches_skeleton_table():
    sk = smpl_skeleton()
    g, p = forward_kinematics(quat.identity((1, 24)), sk.offsets[:1], sk)
    np.testing.assert_allclose(p[0], sk.rest_positions(), atol=1e-12)
    np.testing.assert_allclose(g[0], quat.identity((24,)), atol=1e-12)


@pytest.mark.parametrize("joint_count", [24, 22])
def test_fk_by_tree_levels_equals_joint_by_joint_chaining(random_pose, joint_count):
    """FK handles a depth level at a time; the reference chains G_j = G_parent R_j, p_j = p_parent + G_parent o_j
    one joint at a time, in the file's parents-first order."""
    rot, root = random_pose
    sk = smpl_skeleton().subset(joint_count)
    g, p = forward_kinematics(rot[:, :joint_count], root, sk)
    g_ref, p_ref = np.empty_like(g), np.empty_like(p)
    for j in range(joint_count):
        pj = sk.parents[j]
        if pj < 0:
            g_ref[:, j], p_ref[:, j] = quat.normalize(rot[:, j]), root
        else:
            g_ref[:, j] = quat.multiply(g_ref[:, pj], rot[:, j])
            p_ref[:, j] = p_ref[:, pj] + quat.rotate(g_ref[:, pj], sk.offsets[j])
    np.testing.assert_array_equal(g, g_ref)
    np.testing.assert_array_equal(p, p_ref)
    levels = sk.depth_levels()
    assert sorted(np.concatenate([j for j, _ in levels]).tolist()) == list(range(1, joint_count))
    seen = {0}
    for joints, parents in levels:
        assert set(parents.tolist()) <= seen
        seen |= set(joints.tolist())
    from morph_warp.motion.skeleton import Skeleton

    swapped = Skeleton(sk.names, np.array([-1, 2, 0] + list(sk.parents[3:])), sk.offsets)  # joint 1 before its parent 2
    with pytest.raises(ValueError, match="parent must come before"):
        swapped.depth_levels()


@pytest.mark.parametrize("joint_count", [24, 22])
def test_fk_ik_fk_round_trip_within_1mm(random_pose, joint_count):
    rot, root = random_pose
    _, p = forward_kinematics(rot, root)
    ik = inverse_kinematics(p[:, :joint_count])
    _, p2 = forward_kinematics(ik.rotations, ik.root_translation)
    err = np.linalg.norm(p2[:, :joint_count] - p[:, :joint_count], axis=-1)
    assert err.max() < 1e-3
    assert ik.residual_m.max() < 1e-3


def test_ik_residual_reports_bone_length_drift(random_pose):
    rot, root = random_pose
    _, p = forward_kinematics(rot, root)
    stretched = p.copy()
    stretched[:, 15] += 0.05 * (p[:, 15] - p[:, 12]) / np.linalg.norm(p[:, 15] - p[:, 12], axis=-1, keepdims=True)
    ik = inverse_kinematics(stretched, fit_root=False)
    # the head bone got 5 cm longer; IK keeps the direction, so the head misses by 5 cm, others do not
    np.testing.assert_allclose(ik.residual_m[:, 15], 0.05, atol=1e-4)
    assert np.delete(ik.residual_m, 15, axis=1).max() < 1e-3
    # fitting the root translation spreads the miss and lowers the mean squared error
    fitted = inverse_kinematics(stretched)
    assert np.mean(fitted.residual_m**2) < np.mean(ik.residual_m**2)


def test_pose_bodies_keeps_joint_positions(random_pose):
    rot, root = random_pose
    _, p = forward_kinematics(rot, root)
    m = Motion(joints=p[:, :22], fps=20)
    bodies = pose_bodies(m)
    assert bodies.shape == (p.shape[0], 24, 7)
    np.testing.assert_allclose(bodies[:, :22, :3], p[:, :22], atol=1e-5)
    # 22 joints do not observe the wrist's rotation: the hands extend the forearm by the hand bone
    sk = smpl_skeleton()
    for hand, wrist, elbow in ((22, 20, 18), (23, 21, 19)):
        forearm = p[:, wrist] - p[:, elbow]
        hand_dir = bodies[:, hand, :3] - p[:, wrist]
        np.testing.assert_allclose(np.linalg.norm(hand_dir, axis=-1), np.linalg.norm(sk.offsets[hand]), atol=1e-6)
        cos = np.sum(forearm * hand_dir, -1) / np.linalg.norm(forearm, axis=-1) / np.linalg.norm(hand_dir, axis=-1)
        rest = sk.offsets[wrist] @ sk.offsets[hand] / np.linalg.norm(sk.offsets[wrist]) / np.linalg.norm(sk.offsets[hand])
        np.testing.assert_allclose(cos, rest, atol=1e-4)


def test_pose_bodies_with_the_callers_fk_leaves_it_alone_and_metrics_see_the_rotations_residual(random_pose):
    """A rotation motion whose joints are not its FK: pose_bodies places the bodies at the joints, the caller's FK
    arrays stay as they were, and motion_metrics reports the distance between joints and FK as the IK residual."""
    from morph_warp.metrics import motion_metrics

    rot, root = random_pose
    _, p = forward_kinematics(rot, root)
    joints = p + np.array([0.0, 0.0, 0.01])  # 1 cm above the skeleton's FK
    m = Motion(joints=joints, fps=30, rotations=rot, root_translation=root)
    fk = forward_kinematics(m.rotations, m.root_translation, m.skeleton)  # as motion_metrics computes it
    before = (fk[0].copy(), fk[1].copy())
    bodies = pose_bodies(m, fk=fk)
    np.testing.assert_array_equal(fk[0], before[0])
    np.testing.assert_array_equal(fk[1], before[1])
    np.testing.assert_allclose(bodies[..., :3], joints)
    np.testing.assert_array_equal(bodies, pose_bodies(m))
    for given in (None, fk):
        assert motion_metrics(m, fk=given)["ik_residual_mm"] == pytest.approx(10.0, abs=1e-6)


def test_ik_residual_on_real_mdm_clips_is_bounded(shared_data):
    from morph_warp.motion.formats import read_motions

    clips = read_motions(shared_data / "mdm_text" / "walk_pick_toolbox_results.npy")
    clips += read_motions(shared_data / "mdm_text" / "run_in_circle_results.npy")
    for clip in clips:
        res_mm = inverse_kinematics(clip.joints).residual_m * 1000.0
        print(f"{clip.name}: IK residual mean {res_mm.mean():.1f} mm, max {res_mm.max():.1f} mm")
        # MDM's text clips have a pelvis 4-9 cm shorter than SMPL's (hip and spine1 offsets), so a
        # rigid SMPL skeleton cannot reach every joint; the measured means are 38-55 mm
        assert res_mm.mean() < 70.0
        assert res_mm.max() < 200.0


@pytest.mark.parametrize("category", ["walk", "wave", "kick", "dance"])
def test_ik_of_a_motion_inside_the_limits_stays_inside_them(category):
    """Hips and shoulders take the twist that makes knees and elbows bend about their flexion hinge: IK of
    joint positions made from in-limit rotations gives hinge angles within the limits again (a shortest-arc
    hip gave a wave up to 1.1 rad outside, at the elbows and hips), with the joints reproduced."""
    from morph_warp.motion import joint_coords as jc
    from morph_warp.motion.procedural.compose import build_clip, sample_spec

    clip = build_clip(sample_spec(np.random.default_rng([2, 0]), category, 6.0, 30.0), name=category)
    limits = jc.default_hinge_limits()
    truth = jc.local_rotations_to_joint_q(clip.rotations, clip.root_translation, hinge_limits=limits)[:, 7:].reshape(-1, 23, 3)
    assert np.maximum(limits[..., 0] - truth, truth - limits[..., 1]).max() <= 1e-6
    ik = inverse_kinematics(clip.joints)
    q = jc.local_rotations_to_joint_q(ik.rotations, ik.root_translation, hinge_limits=limits)[:, 7:].reshape(-1, 23, 3)
    assert np.maximum(limits[..., 0] - q, q - limits[..., 1]).max() < 0.1
    assert ik.residual_m.max() < 1e-4


def test_pole_twist_keeps_the_last_bent_frames_twist_through_straight_frames():
    from morph_warp.motion.kinematics import _pole_twist

    # thigh straight down; the shin bends forward (towards -y) in frames 2-3, and is straight in 0-1 and 4-5
    t = 6
    g = quat.identity((t,))
    bone = np.tile([0.0, 0.0, -0.4], (t, 1))
    shin = np.tile([0.0, 0.0, -0.4], (t, 1))
    shin[2:4] = [0.0, -0.3, -0.25]  # bent about -x: the knee's +x flexion needs the hip turned by pi
    out = _pole_twist(g, bone, shin, np.array([1.0, 0.0, 0.0]), max_twist=np.pi)
    angle = quat.angle_between(out, g)
    np.testing.assert_allclose(angle[:2], 0.0, atol=1e-9)  # no bend yet: untwisted
    np.testing.assert_allclose(angle[2:], np.pi, atol=1e-6)  # bent, then carried through the straight frames
    capped = _pole_twist(g, bone, shin, np.array([1.0, 0.0, 0.0]), max_twist=1.0)
    np.testing.assert_allclose(quat.angle_between(capped, g)[2:], 1.0, atol=1e-6)


def test_quat_cross_matches_numpy_with_broadcasting():
    rng = np.random.default_rng(4)
    a, b = rng.normal(size=(7, 1, 3)), rng.normal(size=(5, 3))
    np.testing.assert_allclose(quat.cross(a, b), np.cross(a, b), atol=1e-12)
    np.testing.assert_allclose(quat.cross(a[0, 0], b), np.cross(a[0, 0], b), atol=1e-12)
