"""Retries of rejected clips (``pipeline.retry``): the floor move and its inverse, a try moved back into place,
and ``refine_with_retries`` / ``morph-warp refine --retries`` on CPU with the bundled policy."""

import contextlib
import io
import json

import numpy as np
import pytest

from morph_warp.cli.main import main
from morph_warp.motion import quat
from morph_warp.pipeline.retry import FloorMove

from _tiny import SAMPLE


def _sample(frames: int | None = None):
    """The bundled MDM sample (196 frames at 20 fps), or its first ``frames`` (shorter refines)."""
    from morph_warp.pipeline.refine import read_inputs

    clip = read_inputs([SAMPLE])[0]
    return clip if frames is None else clip.frames(0, frames)


@pytest.fixture(scope="module")
def policy():
    from morph_warp.assets import asset_path
    from morph_warp.pipeline.policy import load_policy

    return load_policy(asset_path("default_policy.pt"))


def test_a_floor_move_and_its_inverse_are_one_rigid_motion():
    rng = np.random.default_rng(0)
    move = FloorMove(1.3, (0.4, -0.2), (0.7, 0.25))
    x = rng.normal(size=(50, 3))
    assert np.allclose(move.points(move.points(x), inverse=True), x, atol=1e-12)
    moved = move.points(x)
    assert np.allclose(moved[:, 2], x[:, 2])  # along the floor only
    assert np.allclose(np.linalg.norm(moved[1:] - moved[:-1], axis=1), np.linalg.norm(x[1:] - x[:-1], axis=1))
    assert np.allclose(move.points(np.array([0.4, -0.2, 1.0])), [1.1, 0.05, 1.0])  # the pivot only shifts
    # a body's point p + R v moves to p' + R' v: positions and orientations move together
    q = quat.normalize(rng.normal(size=(50, 4)))
    v = rng.normal(size=3)
    body = np.concatenate([x, q], axis=1)
    there = move.body_q(body)
    assert np.allclose(move.points(x + quat.rotate(q, v)), there[:, :3] + quat.rotate(there[:, 3:].astype(np.float64), v),
                       atol=1e-5)
    assert np.allclose(move.body_q(there, inverse=True), body, atol=1e-5)
    a, b = FloorMove.draw(_sample(), np.random.default_rng([0, 1])), FloorMove.draw(_sample(), np.random.default_rng([0, 1]))
    assert a == b and -np.pi <= a.angle < np.pi and max(abs(s) for s in a.shift) <= 1.0


def test_a_moved_motion_is_the_heading_turn_and_shift_of_the_augmenter():
    from morph_warp.motion.augment import rotate_heading

    clip = _sample()
    moved = FloorMove.about_start(clip, 2.0, (0.7, -0.4)).motion(clip)
    expected = rotate_heading(clip, 2.0).translated([0.7, -0.4, 0.0])
    assert np.allclose(moved.joints, expected.joints, atol=1e-5)
    if clip.rotations is not None:
        assert np.allclose(np.abs(np.sum(moved.rotations * expected.rotations, axis=-1)), 1.0, atol=1e-5)
        assert np.allclose(moved.root_translation, expected.root_translation, atol=1e-5)


def test_a_try_moved_back_lies_where_the_input_is_with_its_own_error(policy):
    """The sample refined moved, then moved back: frame 0 is the input's start (both simulations start from the
    reference's first frame), the error to the preprocessed input is the try's, the arrays agree with each other."""
    from morph_warp.metrics import mpjpe_mm
    from morph_warp.motion.kinematics import forward_kinematics
    from morph_warp.motion.preprocess import preprocess
    from morph_warp.pipeline.refine import refine_motions
    from morph_warp.pipeline.retry import _moved_back

    clip = _sample(60)
    move = FloorMove.about_start(clip, 2.0, (0.7, -0.4))
    first = refine_motions([clip], policy, device="cpu", workers=1)
    again = refine_motions([move.motion(clip)], policy, device="cpu", workers=1)
    back, sim = _moved_back(again.clips[0], again.simulated[0], first.clips[0], move, attempt=1)
    assert np.allclose(back.refined_joints[0], first.clips[0].refined_joints[0], atol=1e-3)
    assert np.allclose(sim.body_q[0], first.simulated[0].body_q[0], atol=1e-3)
    assert np.allclose(sim.reference_pos, first.simulated[0].reference_pos, atol=1e-4)
    pre = preprocess(clip, max_tilt_deg=policy.max_tilt_deg)[0]
    t = back.refined_joints.shape[0]
    assert abs(mpjpe_mm(pre.joints[:t], back.refined_joints) - again.clips[0].mpjpe_mm) < 0.05
    _, joints = forward_kinematics(back.refined_rotations.astype(np.float64), back.refined_root_translation.astype(np.float64))
    assert np.allclose(joints, back.refined_joints, atol=1e-4)
    assert np.allclose(back.refined_body_q[..., :3], back.refined_joints, atol=1e-5)
    assert np.array_equal(back.input_joints, first.clips[0].input_joints)
    assert back.metrics_before == first.clips[0].metrics_before
    assert back.source["retry"]["attempt"] == 1 and back.source["retry"]["angle_rad"] == 2.0
    assert "retry" not in first.clips[0].source


def test_retries_try_every_rejected_clip_and_keep_the_first_pass_when_none_is_accepted(policy):
    from morph_warp.pipeline.refine import refine_motions
    from morph_warp.pipeline.retry import refine_with_retries, retry_summary

    clip = _sample(40)
    heard = []
    plain = refine_motions([clip], policy, device="cpu", workers=1, tau_m=1e-4)
    tried = refine_with_retries([clip], policy, retries=2, device="cpu", workers=1, tau_m=1e-4,
                                progress=lambda stage, n: heard.append(stage), on_retry=lambda a, n: heard.append((a, n)))
    assert not tried.clips[0].accepted and tried.stats["retried_clips"] == [1, 1]
    assert tried.stats["retry_accepted"] == [0, 0] and tried.settings["retries"] == 2
    assert np.array_equal(tried.clips[0].refined_joints, plain.clips[0].refined_joints)
    assert (1, 1) in heard and (2, 1) in heard and "retry" in heard
    assert tried.simulated_seconds() == pytest.approx(3 * plain.simulated_seconds(), rel=0.05)
    assert retry_summary(tried).endswith("accepted 0 more (try 1: 0 of 1, try 2: 0 of 1)")
    none = refine_with_retries([clip], policy, retries=2, device="cpu", workers=1, tau_m=0.0)
    assert none.stats["retried_clips"] == [] and retry_summary(none) is None


def test_refine_reports_the_retries_and_refuses_a_negative_count(tmp_path, capsys, tiny_checkpoint):
    out = io.StringIO()
    with contextlib.redirect_stdout(out):  # the tiny policy fails the sample within a few steps: short passes
        code = main(["refine", SAMPLE, str(tmp_path / "out.npz"), "--checkpoint", str(tiny_checkpoint), "--retries", "1",
                     "--json", str(tmp_path / "r.json")])
    assert code == 0
    assert "retried rejected clips moved along the floor; accepted 0 more (try 1: 0 of 1)" in out.getvalue()
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["settings"]["retries"] == 1 and report["simulation"]["retried_clips"] == [1]
    assert report["clips"][0]["retry"] is None  # no try was kept
    capsys.readouterr()
    code = main(["refine", SAMPLE, str(tmp_path / "bad.npz"), "--retries", "-1"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "--retries" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "bad.npz").exists()
