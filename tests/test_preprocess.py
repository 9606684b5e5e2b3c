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


def test_a_leaning_run_stays_on_a_level_floor():
    """The tilt correction turns each frame about its own feet and with the facing: a run that leans 17 degrees
    (the ``lean`` artifact, relative to the body) keeps its feet on a level floor and comes out upright in its last frame
    too. A rigid turn of the whole sequence about frame 0's feet (the paper's) lifted it by 2.5 m."""
    from morph_warp.motion.artifacts import lean
    from morph_warp.motion.procedural import build_clip, clip_rng, sample_spec

    run = None
    for i in range(40):  # the first run of this seed that travels at least 8 m and turns at least 60 degrees
        clip = build_clip(sample_spec(clip_rng(5, i), "run", 6.0, 30.0), name="run")
        travel = np.linalg.norm(clip.joints[-1, 0, :2] - clip.joints[0, 0, :2])
        f = clip.joints[:, 1] - clip.joints[:, 2]
        a, b = f[0, :2], f[-1, :2]
        turn = abs(np.degrees(np.arctan2(a[0] * b[1] - a[1] * b[0], a @ b)))
        if travel > 8.0 and turn > 60.0:
            run = clip
            break
    assert run is not None
    leaning = lean(run, 17.0)
    out, report = preprocess(leaning)
    assert report.tilt_corrected
    feet = out.joints[:, [7, 8, 10, 11], 2].min(axis=1)  # lowest ankle or toe joint: the run stays on a level floor
    lows = [feet[i:i + 30].min() for i in range(0, out.frame_count - 29, 30)]
    assert np.ptp(lows) < 0.1  # 7 cm; 2.5 m with the rigid turn
    clean_tilt = first_frame_tilt(run.joints)[0]
    assert first_frame_tilt(leaning.joints)[0] > clean_tilt + 10.0
    assert abs(first_frame_tilt(out.joints)[0] - clean_tilt) < 4.0
