"""Preprocessing (paper Alg. 1): tilt correction above 10 degrees and frame 0 onto the floor."""

import numpy as np
import pytest

from morph_warp.assets import asset_path
from morph_warp.motion import quat
from morph_warp.motion.body_shapes import smpl_body_shapes
from morph_warp.motion.formats import read_motions
from morph_warp.motion.kinematics import forward_kinematics, pose_bodies
from morph_warp.motion.motion import Motion
from morph_warp.motion.preprocess import first_frame_tilt, preprocess, rotate_about
from morph_warp.motion.surface import lowest_height


def standing(frames=5, height=0.3):
    rot = quat.identity((frames, 24))
    root = np.tile([0.0, 0.0, 1.0 + height], (frames, 1))
    _, joints = forward_kinematics(rot, root)
    return Motion(joints=joints, fps=30, rotations=rot, root_translation=root)


def tilted(motion, degrees):
    _, feet, _ = first_frame_tilt(motion.joints)
    return rotate_about(motion, quat.from_axis_angle(np.array([np.radians(degrees), 0.0, 0.0])), feet)


def test_upright_rest_pose_has_small_tilt():
    tilt, _, _ = first_frame_tilt(standing().joints)
    assert tilt < 5.0


@pytest.mark.parametrize("degrees", [20.0, -35.0])
def test_tilt_above_10_degrees_is_corrected(degrees):
    m = tilted(standing(), degrees)
    before, _, _ = first_frame_tilt(m.joints)
    assert before > 10.0
    out, report = preprocess(m)
    assert report.tilt_corrected and report.tilt_deg == pytest.approx(before)
    after, _, _ = first_frame_tilt(out.joints)
    assert after < 0.5
    # rotations and joints stay consistent: FK of the corrected rotations gives the corrected joints
    _, fk = forward_kinematics(out.rotations, out.root_translation)
    np.testing.assert_allclose(fk, out.joints, atol=1e-5)


def test_small_tilt_is_left_alone():
    m = tilted(standing(), 6.0)
    tilt0, _, _ = first_frame_tilt(m.joints)
    out, report = preprocess(m)
    assert not report.tilt_corrected
    assert first_frame_tilt(out.joints)[0] == pytest.approx(tilt0, abs=1e-4)


def test_first_frame_lowest_point_goes_onto_the_floor():
    m = standing(height=0.3)
    out, report = preprocess(m)
    h = lowest_height(smpl_body_shapes(), pose_bodies(out))
    assert h[0] == pytest.approx(0.0, abs=1e-6)
    assert report.height_shift_m < -0.25
    np.testing.assert_allclose(out.joints[..., :2], m.joints[..., :2], atol=1e-6)


def test_real_clip_preprocess_puts_frame0_on_floor_and_keeps_shape():
    clip = read_motions(asset_path("samples/run_in_circle_results.npy"))[0]
    out, report = preprocess(clip)
    h0 = lowest_height(smpl_body_shapes(), pose_bodies(out.frames(0, 1)))[0]
    assert abs(h0) < 1e-5
    # a rigid motion: pairwise joint distances unchanged
    d_in = np.linalg.norm(clip.joints[:, :, None] - clip.joints[:, None], axis=-1)
    d_out = np.linalg.norm(out.joints[:, :, None] - out.joints[:, None], axis=-1)
    np.testing.assert_allclose(d_in, d_out, atol=1e-4)
    assert out.source["preprocess"]["tilt_corrected"] == report.tilt_corrected
