"""Resampling motions between frame rates: duration kept, positions lerped, rotations slerped."""

import numpy as np
import pytest

from morph_warp.motion import quat
from morph_warp.motion.formats import read_motions
from morph_warp.motion.kinematics import forward_kinematics
from morph_warp.motion.motion import Motion
from morph_warp.motion.resample import resample, sample_points


def test_dance_20_to_30_to_20_recovers_positions(shared_data):
    (m,) = read_motions(shared_data / "mdm_dance" / "sample_mWA0_00.npy")
    up = resample(m, 30.0)
    assert up.fps == 30.0 and up.frame_count == 294
    assert up.duration == pytest.approx(m.duration)
    back = resample(up, 20.0)
    assert back.frame_count == m.frame_count and back.duration == pytest.approx(m.duration)
    # even 20 fps frames coincide with 30 fps frames: exact; odd ones are blended with their neighbours
    np.testing.assert_allclose(back.joints[::2], m.joints[::2], atol=1e-6)
    err = np.linalg.norm(back.joints - m.joints, axis=-1)
    assert err.mean() < 0.005
    assert back.name == m.name and back.source["resampled_from_fps"] == 30.0


def test_smooth_motion_round_trip_is_close():
    t = np.arange(100) / 20.0
    joints = np.zeros((100, 22, 3))
    joints[..., 0] = np.sin(0.5 * t)[:, None]
    joints[..., 2] = 1.0 + 0.1 * np.cos(0.3 * t)[:, None] + np.arange(22) * 0.01
    m = Motion(joints=joints, fps=20.0)
    back = resample(resample(m, 30.0), 20.0)
    # interior frames: a blend error of a quarter of the second difference (h^2 x''/4 < 2e-4 m here)
    assert np.abs(back.joints[:-1] - m.joints[:-1]).max() < 2e-4
    # the last 20 fps frame falls between the last 30 fps frame in range and a held one
    assert np.abs(back.joints[-1] - m.joints[-1]).max() < 5e-3


def test_linear_motion_and_uniform_rotation_resample_exactly():
    # root moving at constant velocity, every joint turning at a constant rate about Z
    fps_in, frames = 10.0, 11
    time_in = np.arange(frames) / fps_in
    rate = 1.2  # rad/s
    z_axis = np.array([0.0, 0.0, 1.0])
    rot = quat.from_axis_angle(np.broadcast_to((rate * time_in)[:, None, None] * z_axis, (frames, 24, 3)))
    root = np.stack([0.5 * time_in, np.zeros(frames), np.full(frames, 0.9)], axis=-1)
    _, pos = forward_kinematics(rot, root)
    m = Motion(joints=pos, fps=fps_in, rotations=rot, root_translation=root)
    out = resample(m, 30.0)
    assert out.frame_count == 33
    time_out = np.minimum(np.arange(out.frame_count) / 30.0, time_in[-1])
    want_rot = quat.from_axis_angle(np.broadcast_to((rate * time_out)[:, None, None] * z_axis, (33, 24, 3)))
    assert np.max(quat.angle_between(out.rotations, want_rot)) < 1e-3
    np.testing.assert_allclose(out.root_translation[:, 0], 0.5 * time_out, atol=1e-6)
    assert out.rotations.shape == (33, 24, 4) and out.root_translation.shape == (33, 3)


def test_same_fps_is_a_copy():
    m = Motion(joints=np.ones((4, 22, 3)), fps=20.0, name="x")
    out = resample(m, 20)
    np.testing.assert_array_equal(out.joints, m.joints)
    assert out.joints is not m.joints


@pytest.mark.parametrize(
    "frames,fps_in,fps_out", [(196, 20, 30), (60, 30, 20), (7, 20, 60), (1, 20, 30), (10, 120, 30)]
)
def test_sample_points_keep_duration(frames, fps_in, fps_out):
    lo, hi, w = sample_points(frames, fps_in, fps_out)
    count = lo.shape[0]
    assert abs(count / fps_out - frames / fps_in) <= 0.5 / fps_out + 1e-12
    assert np.all((0 <= lo) & (lo <= hi) & (hi < frames))
    assert np.all((0.0 <= w) & (w < 1.0))
    want = np.minimum(np.arange(count) * fps_in / fps_out, frames - 1)
    np.testing.assert_allclose(np.minimum(lo + w, frames - 1), want)


def test_bad_rates_are_refused():
    with pytest.raises(ValueError):
        sample_points(10, 20.0, 0.0)
    with pytest.raises(ValueError):
        sample_points(0, 20.0, 30.0)
