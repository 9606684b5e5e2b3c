"""Motion readers and writers: real generator outputs, round trips, detection, conversions."""

import os

import numpy as np
import pytest

from morph_warp.errors import InputError
from morph_warp.motion import quat
from morph_warp.motion.formats import FORMATS, detect_format, read_motions, write_motions
from morph_warp.motion.formats.amass import smpl_to_ours
from morph_warp.motion.formats.bvh import euler_to_quat, quat_to_euler
from morph_warp.motion.formats.features263 import recover_joints
from morph_warp.motion.frames import YUP_TO_ZUP_QUAT, yup_to_zup, zup_to_yup
from morph_warp.motion.kinematics import forward_kinematics, inverse_kinematics
from morph_warp.motion.motion import Motion
from morph_warp.motion.skeleton import Skeleton, smpl_skeleton

HEAD, PELVIS = 15, 0


def _random_motion(rng, frames=40, fps=30.0, name="clip", condition="") -> Motion:
    rot = quat.random((frames, 24), rng, max_angle=1.5)
    root = rng.normal(size=(frames, 3)) * 0.3 + np.array([0.0, 0.0, 0.9])
    _, pos = forward_kinematics(rot, root)
    return Motion(joints=pos, fps=fps, rotations=rot, root_translation=root, name=name, condition=condition)


def _mean_bone_length_error(joints: np.ndarray) -> float:
    sk = smpl_skeleton()
    j = joints.shape[1]
    kids = np.arange(1, j)
    lengths = np.linalg.norm(joints[:, kids] - joints[:, sk.parents[kids]], axis=-1)
    return float(np.mean(np.abs(lengths.mean(axis=0) - sk.bone_lengths()[kids])))


# ---------------------------------------------------------------------------------- real shared files


def test_mdm_text_clips(shared_data):
    paths = sorted((shared_data / "mdm_text").glob("*_results.npy"))
    assert len(paths) == 2
    motions = [m for p in paths for m in read_motions(p)]
    assert len(motions) == 4
    by_name = {m.name: m for m in motions}
    run = by_name["run_in_circle_results_sample00_rep00"]
    assert run.condition == "A person is running in circle"
    assert run.frame_count == 196
    assert np.median(run.joints[:, HEAD, 2] - run.joints[:, PELVIS, 2]) > 0.5
    walks = [m for m in motions if m.name.startswith("walk_pick_toolbox_results")]
    assert [m.source["repetition"] for m in walks] == [0, 1, 2]
    assert all(m.frame_count == 60 for m in walks)
    assert all(m.condition == "the person walked forward and is picking up his toolbox." for m in walks)
    for m in motions:
        assert m.fps == 20.0 and m.joint_count == 22
        assert m.source["format"] == "mdm" and m.source["fps_in"] == 20.0
        # Z-up: the head is above the pelvis (the toolbox clips bend over) and the feet near the floor
        assert np.mean(m.joints[:, HEAD, 2] > m.joints[:, PELVIS, 2]) > 0.95
        assert abs(np.median(m.joints[:, :, 2].min(axis=1))) < 0.1
        assert _mean_bone_length_error(m.joints) < 0.04


def test_mdm_lengths_are_honoured(tmp_path, shared_data):
    data = np.load(shared_data / "mdm_text" / "walk_pick_toolbox_results.npy", allow_pickle=True).item()
    data["lengths"] = np.array([60, 25, 1])
    path = tmp_path / "results.npy"
    np.save(path, data, allow_pickle=True)
    motions = read_motions(path)
    assert [m.frame_count for m in motions] == [60, 25, 1]
    expected = yup_to_zup(np.transpose(data["motion"][1, :, :, :25], (2, 0, 1)))
    np.testing.assert_array_equal(motions[1].joints, expected.astype(np.float32))


def test_dance_features_recover_plausible_bodies(shared_data):
    paths = sorted((shared_data / "mdm_dance").glob("sample_*.npy"))
    assert len(paths) == 10
    for p in paths:
        assert detect_format(p) == "features263"
        (m,) = read_motions(p)
        assert m.frame_count == 196 and m.fps == 20.0 and m.joint_count == 22
        assert m.name == p.stem and m.source["format"] == "features263"
        assert _mean_bone_length_error(m.joints) < 0.03
        assert np.median(m.joints[:, HEAD, 2] - m.joints[:, PELVIS, 2]) > 0.2


def test_features263_recovery_inverts_the_documented_encoding():
    # build features from a known motion following the documented layout, then recover it
    rng = np.random.default_rng(3)
    t = 30
    heading_angle = np.cumsum(rng.normal(scale=0.1, size=t))  # full angle about +Y per frame
    root = np.cumsum(rng.normal(scale=0.05, size=(t, 3)), axis=0)
    root[:, 1] = 0.9 + 0.05 * np.sin(np.arange(t))
    body = rng.normal(scale=0.3, size=(t, 21, 3))
    world = np.concatenate([root[:, None], body + root[:, None] * np.array([1.0, 0.0, 1.0])], axis=1)
    half = heading_angle / 2
    heading = np.stack([np.zeros(t), np.sin(half), np.zeros(t), np.cos(half)], axis=-1)
    feats = np.zeros((t, 263))
    feats[:-1, 0] = half[1:] - half[:-1]
    vel = quat.rotate(heading[1:], root[1:] - root[:-1])
    feats[:-1, 1:3] = vel[:, [0, 2]]
    feats[:, 3] = root[:, 1]
    local = quat.rotate(heading[:, None], world[:, 1:] - root[:, None] * np.array([1.0, 0.0, 1.0]))
    feats[:, 4:67] = local.reshape(t, 63)
    recovered = recover_joints(feats)
    # recovery starts at heading 0 and the XZ origin: the result is the motion with frame 0's heading and XZ removed
    start = heading[0]
    expected = quat.rotate(start, world - root[0] * np.array([1.0, 0.0, 1.0]))
    np.testing.assert_allclose(recovered, expected, atol=1e-9)


# ---------------------------------------------------------------------------------- round trips


def test_ours_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(0)
    a = _random_motion(rng, name="a", condition="a person jumps")
    a.source = {"path": "x.npy", "format": "mdm", "fps_in": 20.0, "row": np.int64(3)}
    joints_only = Motion(joints=rng.normal(size=(7, 22, 3)), fps=20.0, name="b", condition="")
    sk = smpl_skeleton()
    custom = Skeleton(sk.names, sk.parents.copy(), sk.offsets * 1.1)
    rot = quat.random((5, 24), rng)
    _, pos = forward_kinematics(rot, np.zeros((5, 3)), custom)
    c = Motion(joints=pos, fps=60.0, rotations=rot, root_translation=np.zeros((5, 3)), skeleton=custom, name="c")
    path = write_motions(tmp_path / "clips.npz", [a, joints_only, c])
    assert sorted(os.listdir(tmp_path)) == ["clips.npz"]  # the temporary file was replaced away
    assert detect_format(path) == "ours"
    back = read_motions(path)
    assert [m.name for m in back] == ["a", "b", "c"]
    for orig, got in zip([a, joints_only, c], back):
        np.testing.assert_array_equal(got.joints, orig.joints)
        assert got.fps == orig.fps and got.condition == orig.condition
        if orig.rotations is None:
            assert got.rotations is None and got.root_translation is None
        else:
            np.testing.assert_array_equal(got.rotations, orig.rotations)
            np.testing.assert_array_equal(got.root_translation, orig.root_translation)
        assert got.skeleton.names == orig.skeleton.names
        np.testing.assert_array_equal(got.skeleton.offsets, orig.skeleton.offsets)
        np.testing.assert_array_equal(got.skeleton.parents, orig.skeleton.parents)
    assert back[0].skeleton is smpl_skeleton()
    assert back[0].source["stored"] == {"path": "x.npy", "format": "mdm", "fps_in": 20.0, "row": 3}
    assert back[0].source["format"] == "ours"


def test_humanml3d_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(1)
    yup = rng.normal(size=(12, 22, 3)).astype(np.float32)
    src = tmp_path / "in.npy"
    np.save(src, yup)
    assert detect_format(src) == "humanml3d"
    (m,) = read_motions(src)
    assert m.fps == 20.0 and m.name == "in"
    np.testing.assert_array_equal(m.joints, yup_to_zup(yup))
    out = write_motions(tmp_path / "out.npy", m)
    np.testing.assert_array_equal(np.load(out), yup)
    (again,) = read_motions(out, fps=30)
    assert again.fps == 30.0
    np.testing.assert_array_equal(again.joints, m.joints)


@pytest.mark.parametrize("order", ["ZXY", "XYZ"])
def test_bvh_round_trip_within_1mm(tmp_path, order):
    rng = np.random.default_rng(2)
    m = _random_motion(rng, frames=25, fps=30.0)
    path = write_motions(tmp_path / "clip.bvh", m, order=order)
    text = path.read_text()
    assert f"CHANNELS 6 Xposition Yposition Zposition {' '.join(a + 'rotation' for a in order)}" in text
    assert "Frame Time: 0.03333333333" in text
    assert detect_format(path) == "bvh"
    (back,) = read_motions(path)
    assert back.fps == 30.0 and back.frame_count == 25
    _, fk = forward_kinematics(m.rotations, m.root_translation)
    assert np.abs(back.joints - fk).max() < 1e-3
    np.testing.assert_allclose(back.skeleton.offsets, smpl_skeleton().offsets, atol=1e-8)
    assert np.max(quat.angle_between(back.rotations, m.rotations)) < 1e-4


def test_bvh_is_yup_centimetres(tmp_path):
    sk = smpl_skeleton()
    root = np.array([[0.5, -0.2, 0.9]])
    m = Motion(joints=sk.rest_positions()[None], fps=20.0, rotations=quat.identity((1, 24)), root_translation=root)
    lines = write_motions(tmp_path / "rest.bvh", m).read_text().splitlines()
    first_frame = np.array(lines[-1].split(), dtype=float)
    np.testing.assert_allclose(first_frame[:3], zup_to_yup(root[0]) * 100, atol=1e-6)  # (50, 90, 20) cm
    np.testing.assert_allclose(first_frame[3:], 0.0, atol=1e-6)
    pelvis_offset = np.array(lines[3].split()[1:], dtype=float)
    np.testing.assert_allclose(pelvis_offset, zup_to_yup(sk.offsets[0]) * 100, atol=1e-6)


def test_bvh_from_joints_uses_inverse_kinematics(tmp_path, shared_data):
    (m,) = read_motions(shared_data / "mdm_text" / "run_in_circle_results.npy")
    m = m.copy(joints=m.joints[:20])
    (back,) = read_motions(write_motions(tmp_path / "run.bvh", m))
    ik = inverse_kinematics(m.joints)
    _, fk = forward_kinematics(ik.rotations, ik.root_translation)
    assert back.joint_count == 24
    assert np.abs(back.joints - fk).max() < 1e-3
    assert back.fps == 20.0


@pytest.mark.parametrize("order", ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"])
def test_euler_conversion_round_trip(order):
    rng = np.random.default_rng(4)
    q = quat.random((200,), rng)
    angles = quat_to_euler(q, order)
    assert np.all(np.abs(angles[:, 1]) <= np.pi / 2 + 1e-12)
    assert np.max(quat.angle_between(euler_to_quat(angles, order), q)) < 1e-6
    locked = euler_to_quat(np.array([[0.4, np.pi / 2, -0.3], [1.2, -np.pi / 2, 0.7]]), order)
    assert np.max(quat.angle_between(euler_to_quat(quat_to_euler(locked, order), order), locked)) < 1e-6


def test_euler_order_is_intrinsic_in_listed_order():
    # "ZXY" with only a Z angle and an X angle: Rz(a) * Rx(b)
    q = euler_to_quat(np.array([0.3, 0.5, 0.0]), "ZXY")
    expected = quat.multiply(quat.from_axis_angle([0, 0, 0.3]), quat.from_axis_angle([0.5, 0, 0]))
    assert quat.angle_between(q, expected) < 1e-12


# ---------------------------------------------------------------------------------- AMASS


def _amass_file(tmp_path, poses, trans, **extra):
    path = tmp_path / "amass_clip.npz"
    np.savez(path, poses=poses, trans=trans, **extra)
    return path


def test_amass_upright_root_orient_gives_the_rest_skeleton(tmp_path):
    # AMASS clips stand up through root_orient = +90 degrees about X (Y-up template into Z-up world)
    poses = np.zeros((3, 72))
    poses[:, :3] = quat.to_axis_angle(YUP_TO_ZUP_QUAT)
    path = _amass_file(tmp_path, poses, np.zeros((3, 3)), mocap_framerate=np.array(120.0), betas=np.zeros(16))
    assert detect_format(path) == "amass"
    (m,) = read_motions(path)
    sk = smpl_skeleton()
    rest = sk.rest_positions()
    assert m.fps == 120.0 and m.joint_count == 24
    np.testing.assert_allclose(m.joints - m.joints[:, :1], np.broadcast_to(rest - rest[0], (3, 24, 3)), atol=1e-6)
    np.testing.assert_allclose(m.root_translation[0], zup_to_yup(sk.offsets[0]), atol=1e-7)
    assert np.all(m.joints[:, HEAD, 2] > m.joints[:, PELVIS, 2] + 0.5)
    assert m.source["ignored"] == ["betas"] and "betas" in m.source["note"]


def test_amass_zero_pose_is_the_yup_template_in_the_zup_world(tmp_path):
    path = _amass_file(tmp_path, np.zeros((2, 156)), np.zeros((2, 3)), mocap_framerate=60)
    (m,) = read_motions(path)
    sk = smpl_skeleton()
    template_yup = zup_to_yup(sk.rest_positions())
    np.testing.assert_allclose(m.joints[0], template_yup, atol=1e-6)  # lying along +Y
    assert m.joints[0, HEAD, 1] > m.joints[0, PELVIS, 1] + 0.5


def test_amass_conversion_matches_smpl_forward_kinematics_in_its_own_frame(tmp_path):
    # SMPL FK done directly with Y-up template offsets and the file's rotations (Z-up world)
    rng = np.random.default_rng(5)
    t = 6
    poses = rng.normal(scale=0.5, size=(t, 72))
    trans = rng.normal(size=(t, 3))
    sk = smpl_skeleton()
    offsets_yup = zup_to_yup(sk.offsets)
    q = quat.from_axis_angle(poses.reshape(t, 24, 3))
    g = np.empty_like(q)
    p = np.empty((t, 24, 3))
    for j in range(24):
        parent = sk.parents[j]
        if parent < 0:
            g[:, j] = q[:, j]
            p[:, j] = trans + offsets_yup[0]
        else:
            g[:, j] = quat.multiply(g[:, parent], q[:, j])
            p[:, j] = p[:, parent] + quat.rotate(g[:, parent], offsets_yup[j])
    (m,) = read_motions(_amass_file(tmp_path, poses, trans), fps=30)
    np.testing.assert_allclose(m.joints, p, atol=1e-5)
    rotations, root = smpl_to_ours(poses, trans)
    np.testing.assert_allclose(m.rotations, rotations, atol=1e-6)
    np.testing.assert_allclose(m.root_translation, root, atol=1e-6)


# ---------------------------------------------------------------------------------- dispatch


def test_explicit_format_overrides_detection(tmp_path):
    path = tmp_path / "joints.npy"
    np.save(path, np.zeros((5, 22, 3), dtype=np.float32))
    assert detect_format(path) == "humanml3d"
    with pytest.raises(InputError, match="features must have shape"):
        read_motions(path, format="features263")
    assert read_motions(path, format="HumanML3D")[0].frame_count == 5


def test_detection_by_content_without_extension(tmp_path):
    path = tmp_path / "clip"
    with open(path, "wb") as fh:
        np.save(fh, np.zeros((4, 263), dtype=np.float32))
    assert detect_format(path) == "features263"


def test_registry_lists_readers_and_writers():
    assert set(FORMATS) == {"humanml3d", "features263", "mdm", "amass", "ours", "bvh", "refined"}
    assert {n for n, s in FORMATS.items() if s.write is not None} == {"humanml3d", "ours", "bvh"}
