"""Metamorphic tests of the physical-plausibility metrics on hand-posed SMPL humanoids."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from morph_warp.metrics import (
    bone_length_std_mm,
    clip_metrics,
    contact_metrics,
    jitter,
    motion_metrics,
    mpjpe_mm,
    pfc_score,
)
from morph_warp.motion import quat
from morph_warp.motion.body_shapes import BOX, CAPSULE, SPHERE, BodyShapes
from morph_warp.motion.kinematics import forward_kinematics, pose_bodies
from morph_warp.motion.motion import Motion
from morph_warp.motion.skeleton import smpl_skeleton
from morph_warp.motion.surface import foot_lowest_points, lowest_height

FPS = 20.0
FRAMES = 24
LEFT_LEG = (1, 4, 7, 10)
RIGHT_HIP = 2


def _capsule_along(offset, radius):
    """Capsule pos, quat, size spanning a bone from its body origin to ``offset``."""
    length = float(np.linalg.norm(offset))
    q = quat.between(np.array([0.0, 0.0, 1.0]), offset / length)
    return offset / 2.0, q, (radius, length / 2.0, 0.0)


@pytest.fixture(scope="module")
def shapes() -> BodyShapes:
    """A small humanoid: spheres on the trunk and arms, capsule legs, box feet and toes whose
    bottoms are level in the rest pose."""
    sk = smpl_skeleton()
    rest = sk.rest_positions()
    floor = min(rest[10, 2], rest[11, 2]) - 0.015
    body, kind, pos, rot, size, names = [], [], [], [], [], []

    def add(b, k, p, q, s, name):
        body.append(b), kind.append(k), pos.append(p), rot.append(q), size.append(s), names.append(name)

    for j in (0, 3, 6, 9, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23):
        add(j, SPHERE, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), (0.06, 0.0, 0.0), sk.names[j])
    for j, child, r in ((1, 4, 0.06), (2, 5, 0.06), (4, 7, 0.05), (5, 8, 0.05)):
        p, q, s = _capsule_along(sk.offsets[child], r)
        add(j, CAPSULE, p, q, s, sk.names[j])
    feet = []
    for j, hz, forward in ((7, 0.03, -0.06), (10, 0.01, -0.03), (8, 0.03, -0.06), (11, 0.01, -0.03)):
        feet.append(len(body))
        add(j, BOX, (0.0, forward, floor + hz - rest[j, 2]), (0.0, 0.0, 0.0, 1.0), (0.045, 0.07, hz), sk.names[j])
    return BodyShapes(
        body=np.array(body, np.int32),
        kind=np.array(kind, np.int32),
        pos=np.array(pos, float),
        quat=np.array(rot, float),
        size=np.array(size, float),
        foot=np.array(feet, np.int32),
        names=tuple(names),
    )


def pose(rotations, root):
    """Joints (T, 24, 3) and body transforms (T, 24, 7) by forward kinematics on SMPL."""
    g, p = forward_kinematics(rotations, root)
    return p, np.concatenate([p, g], axis=-1)


def grounded(shapes, rotations, root):
    """Pose a clip and shift it vertically so that its lowest point in frame 0 is on the floor."""
    _, bt = pose(rotations, root)
    root = root - [0.0, 0.0, lowest_height(shapes, bt[:1])[0]]
    return pose(rotations, root)


def standing(shapes, frames=FRAMES):
    rotations = np.tile([0.0, 0.0, 0.0, 1.0], (frames, 24, 1))
    root = np.tile(smpl_skeleton().rest_positions()[0], (frames, 1))
    return grounded(shapes, rotations, root)


def walking_in_place(shapes, frames=FRAMES):
    """The left leg stays planted while the right leg swings in the air and the upper body sways."""
    phase = np.sin(np.linspace(0.0, 4.0 * np.pi, frames))
    rotations = np.tile([0.0, 0.0, 0.0, 1.0], (frames, 24, 1))
    hip = np.zeros((frames, 3))
    hip[:, 0] = -0.8 + 0.2 * phase  # flexion about the left-right axis, 0.6 to 1.0 rad
    rotations[:, RIGHT_HIP] = quat.from_axis_angle(hip)
    knee = np.zeros((frames, 3))
    knee[:, 0] = 0.6 + 0.2 * phase
    rotations[:, 5] = quat.from_axis_angle(knee)
    sway = np.zeros((frames, 3))
    sway[:, 2] = 0.3 * phase
    rotations[:, 9] = quat.from_axis_angle(sway)
    arms = np.zeros((frames, 3))
    arms[:, 1] = 0.8 * phase
    rotations[:, 16] = quat.from_axis_angle(arms)
    rotations[:, 17] = quat.from_axis_angle(-arms)
    root = np.tile(smpl_skeleton().rest_positions()[0], (frames, 1))
    return grounded(shapes, rotations, root)


def shifted(clip, offset):
    joints, bt = clip
    bt = bt.copy()
    bt[..., :3] += offset
    return joints + offset, bt


def test_the_walking_pose_is_what_the_tests_assume(shapes):
    joints, bt = walking_in_place(shapes)
    feet = foot_lowest_points(shapes, bt)
    assert np.all(np.abs(feet[:, :2, 2]) < 1e-9)  # left foot and toe on the floor
    assert np.all(feet[:, 2:, 2] > 0.02)  # right foot and toe in the air
    assert np.ptp(feet[:, 2:, 1]) > 0.1  # ... and swinging
    assert np.ptp(joints[:, 20, 0]) > 0.05  # the arms move
    np.testing.assert_allclose(lowest_height(shapes, bt), 0.0, atol=1e-9)


def test_lifting_a_clip_10cm_raises_float_by_100mm(shapes):
    for clip in (standing(shapes), walking_in_place(shapes)):
        low = clip_metrics(*shifted(clip, [0.0, 0.0, 0.02]), FPS, shapes)
        high = clip_metrics(*shifted(clip, [0.0, 0.0, 0.12]), FPS, shapes)
        assert low["float_mm"] == pytest.approx(15.0, abs=0.01)
        assert high["float_mm"] - low["float_mm"] == pytest.approx(100.0, abs=0.01)
        assert high["penetrate_mm"] == 0.0 and low["penetrate_mm"] == 0.0


def test_lowering_a_clip_3cm_raises_penetrate_by_30mm(shapes):
    for clip in (standing(shapes), walking_in_place(shapes)):
        base = clip_metrics(*clip, FPS, shapes)
        low = clip_metrics(*shifted(clip, [0.0, 0.0, -0.03]), FPS, shapes)
        assert base["penetrate_mm"] == pytest.approx(0.0, abs=1e-3)
        assert low["penetrate_mm"] - base["penetrate_mm"] == pytest.approx(30.0, abs=0.01)
        assert low["float_mm"] == 0.0 and base["float_mm"] == 0.0


def test_pinned_feet_do_not_skate(shapes):
    for clip in (standing(shapes), walking_in_place(shapes)):
        assert clip_metrics(*clip, FPS, shapes)["skate_mm"] == pytest.approx(0.0, abs=1e-4)


def test_sliding_planted_feet_1cm_per_frame_skates_10mm(shapes):
    slide = np.zeros((FRAMES, 1, 3))
    slide[:, 0, 0] = 0.006 * np.arange(FRAMES)
    slide[:, 0, 1] = 0.008 * np.arange(FRAMES)
    for clip in (standing(shapes), walking_in_place(shapes)):
        m = clip_metrics(*shifted(clip, slide), FPS, shapes)
        assert m["skate_mm"] == pytest.approx(10.0, abs=0.01)
        # the same slide in the air is not skating
        assert clip_metrics(*shifted(clip, slide + [0, 0, 0.05]), FPS, shapes)["skate_mm"] == 0.0


def test_skate_counts_only_points_on_the_floor_in_both_frames():
    feet = np.zeros((3, 4, 3))
    feet[1, 0, 0] = 0.02  # left foot slides 2 cm in transition 0 ...
    feet[2, 0, 0] = 0.02
    feet[:, 2:, 2] = 0.1  # ... right foot moves in the air
    feet[:, 2:, 0] = [[0.0], [0.5], [1.0]]
    m = contact_metrics(np.zeros(3), feet)
    # transition 0: two contact points (0.02 m and 0 m) -> 0.01 m; transition 1: 0
    assert m["skate_mm"] == pytest.approx(5.0, abs=1e-4)


def test_mpjpe_of_a_clip_with_itself_and_with_a_1cm_shift(shapes):
    joints, _ = walking_in_place(shapes)
    assert mpjpe_mm(joints, joints) == pytest.approx(0.0, abs=1e-6)
    assert mpjpe_mm(joints, joints + [0.0, 0.01, 0.0]) == pytest.approx(10.0, abs=1e-3)
    assert mpjpe_mm(joints[:, :22], joints + [0.006, 0.0, 0.008]) == pytest.approx(10.0, abs=1e-3)


def test_mpjpe_uses_24_joints_only_when_both_have_them(shapes):
    joints, _ = standing(shapes)
    moved = joints.copy()
    moved[:, 22:] += [0.0, 0.0, 0.24]  # only the hands move
    assert mpjpe_mm(joints, moved) == pytest.approx(20.0, abs=1e-3)
    assert mpjpe_mm(joints[:, :22], moved) == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(ValueError, match="frames"):
        mpjpe_mm(joints, joints[:-1])


def test_pfc_hand_computed():
    # the root accelerates upwards at a constant rate (normalised acceleration 1 in every frame);
    # the left ankle and toe step 1 cm and 2 cm per frame, the right ones 3 cm and 4 cm
    t = np.arange(10)
    joints = np.zeros((10, 22, 3))
    joints[:, 0, 2] = 0.5 * 9.0 * (t / FPS) ** 2
    joints[:, 7, 0], joints[:, 10, 0] = 0.01 * t, 0.02 * t
    joints[:, 8, 1], joints[:, 11, 1] = 0.04 * t, 0.03 * t
    assert pfc_score(joints, FPS) == pytest.approx(10000 * 0.01 * 0.03, rel=1e-9)
    assert pfc_score(joints, 30.0) == pytest.approx(pfc_score(joints, FPS), rel=1e-12)
    # a planted foot on either side, or a root that only falls (clamped to zero), scores 0
    planted = joints.copy()
    planted[:, 10] = 0.0
    assert pfc_score(planted, FPS) == 0.0
    falling = joints.copy()
    falling[:, 0, 2] *= -1.0
    assert pfc_score(falling, FPS) == 0.0


def test_jitter_and_bone_std_hand_computed(shapes):
    joints, _ = standing(shapes)
    t = np.arange(FRAMES)[:, None, None] / FPS
    assert jitter(joints + 0.3 * t + 0.7 * t**2, FPS) == pytest.approx(0.0, abs=1e-6)
    assert jitter(joints + [0.0, 0.0, 2.0] * t**3, FPS) == pytest.approx(12.0, rel=1e-6)
    assert bone_length_std_mm(joints + 0.3 * t) == pytest.approx(0.0, abs=1e-9)
    stretched = joints.copy()
    direction = joints[0, 15] - joints[0, 12]
    direction /= np.linalg.norm(direction)
    stretched[:, 15] += 0.021 * np.where(np.arange(FRAMES) % 2, 1.0, -1.0)[:, None] * direction
    assert bone_length_std_mm(stretched) == pytest.approx(1.0, rel=1e-9)  # 21 mm on 1 of 21 bones


def test_the_metrics_do_not_depend_on_the_memory_layout_of_the_joints():
    """The same numbers laid out frames-innermost (as an MDM results.npy's clips are, (J, 3, T) seen as (T, J, 3))
    and C-contiguous (as they arrive in refine's worker processes, unpickled) give the same metrics to the bit.
    NumPy's own mean sums a non-contiguous array in another order; before ``ordered_mean`` the jitter of 8 of these
    30 clips differed in the last bit."""
    from morph_warp.metrics.physical import ordered_mean

    for seed in range(30):
        rng = np.random.default_rng(seed)
        joints = rng.normal(scale=0.3, size=(196, 22, 3)).astype(np.float32)
        frames_inner = np.ascontiguousarray(joints.transpose(1, 2, 0)).transpose(2, 0, 1)
        assert not frames_inner.flags["C_CONTIGUOUS"] and np.array_equal(frames_inner, joints)
        for metric in (jitter, pfc_score):
            assert metric(frames_inner, 20.0) == metric(joints, 20.0), (seed, metric.__name__)
        assert bone_length_std_mm(frames_inner) == bone_length_std_mm(joints), seed
    values = np.random.default_rng(0).normal(size=2000) * 1e3
    assert ordered_mean(values) == pytest.approx(values.mean(), rel=1e-12)
    assert ordered_mean(values.reshape(40, 50).T) == ordered_mean(values.reshape(40, 50).T.copy())
    with pytest.raises(ValueError):
        ordered_mean([])


def test_clip_metrics_keys_and_validation(shapes):
    joints, bt = walking_in_place(shapes)
    m = clip_metrics(joints, bt, FPS, shapes)
    assert set(m) == {"penetrate_mm", "float_mm", "skate_mm", "pfc", "jitter", "bone_std_mm"}
    assert all(isinstance(v, float) and np.isfinite(v) for v in m.values())
    assert m["bone_std_mm"] == pytest.approx(0.0, abs=1e-9)  # FK keeps bone lengths
    with pytest.raises(ValueError, match="at least 4 frames"):
        clip_metrics(joints[:3], bt[:3], FPS, shapes)
    with pytest.raises(ValueError, match="body_transforms"):
        clip_metrics(joints, bt[:-1], FPS, shapes)
    with pytest.raises(ValueError, match="fps"):
        clip_metrics(joints, bt, 0.0, shapes)


def test_motion_metrics_poses_the_motion(shapes):
    joints, bt = walking_in_place(shapes)
    motion = Motion(joints=joints[:, :22], fps=FPS)
    m = motion_metrics(motion, "cpu", shapes)
    ref = clip_metrics(motion.joints, pose_bodies(motion), FPS, shapes)
    residual = m.pop("ik_residual_mm")
    assert m == pytest.approx(ref)
    # FK-generated joints have the skeleton's bone lengths: the retarget is exact
    assert 0.0 <= residual < 1e-3
    assert m["penetrate_mm"] < 5.0 and m["float_mm"] < 5.0


def test_default_shapes_are_the_humanoid(shapes):
    from morph_warp.motion.body_shapes import smpl_body_shapes

    joints, bt = standing(smpl_body_shapes())
    base = clip_metrics(joints, bt, FPS)
    lifted = clip_metrics(*shifted((joints, bt), [0.0, 0.0, 0.1]), FPS)
    assert base["penetrate_mm"] == pytest.approx(0.0, abs=1e-3) and base["float_mm"] == 0.0
    assert lifted["float_mm"] == pytest.approx(95.0, abs=0.01)


def test_motion_metrics_default_shapes_on_a_grounded_standing_motion():
    from morph_warp.motion.body_shapes import smpl_body_shapes

    rotations = np.tile([0.0, 0.0, 0.0, 1.0], (FRAMES, 24, 1))
    root = np.tile(smpl_skeleton().rest_positions()[0], (FRAMES, 1))
    joints, _ = grounded(smpl_body_shapes(), rotations, root)
    motion = Motion(joints=joints, fps=FPS, rotations=rotations, root_translation=joints[:, 0])
    m = motion_metrics(motion)
    assert m["penetrate_mm"] == pytest.approx(0.0, abs=1e-3)
    assert m["float_mm"] == 0.0 and m["skate_mm"] == 0.0 and m["pfc"] == 0.0
    assert m["jitter"] == pytest.approx(0.0, abs=1e-3)


DATA = (Path(__file__).parents[1] / ".." / "shared" / "data").resolve()


@pytest.mark.skipif(not DATA.is_dir(), reason="shared generator outputs are not present")
def test_real_generator_outputs_dance_floats_text_does_not():
    from morph_warp.motion.formats import read_motions

    dance = read_motions(DATA / "mdm_dance" / "sample_mBR0_00.npy")[0]
    text = read_motions(DATA / "mdm_text" / "run_in_circle_results.npy")[0]
    dance_m, text_m = motion_metrics(dance), motion_metrics(text)
    assert dance_m["float_mm"] > 50.0  # the data README: ~12 cm above the floor on average
    assert text_m["float_mm"] < 5.0
    assert text_m["bone_std_mm"] > 1.0  # MDM's changing bone lengths
