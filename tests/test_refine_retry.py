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


def test_the_tries_run_in_the_first_pass_pool_with_its_input_metrics(policy, monkeypatch):
    """With worker processes the first pass and its tries share one pool (a try starts no processes of its own) and
    a try takes the first pass's input metrics instead of computing them for the moved copy: the same results as in
    one process. Batches of one clip: on CPU the pool's processes simulate them, in the first pass and in the try."""
    from morph_warp.pipeline import clip_workers
    from morph_warp.pipeline.refine import refine_motions
    from morph_warp.pipeline.retry import refine_with_retries

    clip = _sample(40)
    one = refine_with_retries([clip, clip], policy, retries=1, device="cpu", workers=1, batch=1, tau_m=1e-4)
    entered = []
    real_enter = clip_workers.ClipPool.__enter__
    monkeypatch.setattr(clip_workers.ClipPool, "__enter__", lambda pool: entered.append(pool.workers) or real_enter(pool))
    two = refine_with_retries([clip, clip], policy, retries=1, device="cpu", workers=2, batch=1, tau_m=1e-4)
    assert entered == [2] and two.stats["retried_clips"] == [2]
    first, retry = two.stats["pass_timings"]  # each pass's own seconds, which the result's timings sum
    assert (first["clips"], retry["clips"]) == (2, 2) and retry["input_metrics_compute_s"] == 0.0
    assert two.timings["simulate_s"] == pytest.approx(first["simulate_s"] + retry["simulate_s"])
    for a, b in zip(one.clips, two.clips):
        assert np.array_equal(a.refined_joints, b.refined_joints) and a.metrics_before == b.metrics_before
    # given input metrics are kept as they are, and none are computed
    given = [{"penetrate_mm": 1.0}]
    kept = refine_motions([clip], policy, device="cpu", workers=1, tau_m=1e-4, metrics_before=given)
    assert kept.clips[0].metrics_before is given[0] and kept.timings["input_metrics_compute_s"] == 0.0
    with pytest.raises(ValueError, match="metrics_before"):
        refine_motions([clip], policy, device="cpu", workers=1, metrics_before=[])
    with pytest.raises(TypeError, match="metrics_before"):
        refine_with_retries([clip], policy, retries=1, device="cpu", workers=1, metrics_before=given)
    with pytest.raises(ValueError, match="not entered"):
        refine_motions([clip], policy, device="cpu", pool=clip_workers.ClipPool(2))


def test_refine_with_retries_checks_its_arguments_before_the_workers(policy):
    """A bad --tau is reported as such even with a bad --workers too (the pool is sized after the checks)."""
    from morph_warp.errors import InputError
    from morph_warp.pipeline.retry import refine_with_retries

    with pytest.raises(InputError, match="--tau"):
        refine_with_retries([_sample(40)], policy, retries=1, device="cpu", workers=0, tau_m=-1.0)
    with pytest.raises(InputError, match="no clips"):
        refine_with_retries([], policy, retries=1, device="cpu", workers=0)
    with pytest.raises(InputError, match="--workers"):
        refine_with_retries([_sample(40)], policy, retries=1, device="cpu", workers=0)
    # the checks see refine_motions' own defaults: an overlap over half of the default chunk is refused
    with pytest.raises(InputError, match="--chunk-overlap-seconds"):
        refine_with_retries([_sample(40)], policy, retries=1, device="cpu", chunk_overlap_s=1e4)
    with pytest.raises(TypeError, match="no_such_option"):
        refine_with_retries([_sample(40)], policy, retries=1, no_such_option=1)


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


def test_a_moved_reference_is_the_reference_of_the_moved_clip(policy):
    """Parallel tries move the prepared reference instead of preparing the moved input again: the same arrays, to
    float32 rounding (orientations up to the sign of the quaternion)."""
    from morph_warp.pipeline.refine import prepare_reference
    from morph_warp.pipeline.retry import moved_reference_arrays

    clip = _sample(60)
    move = FloorMove.about_start(clip, 2.0, (0.7, -0.4))
    hz = float(policy.env_config.control_hz)
    _, parts = prepare_reference(clip, policy.max_tilt_deg, hz)
    _, expected = prepare_reference(move.motion(clip), policy.max_tilt_deg, hz)
    moved = moved_reference_arrays(parts, move)
    assert set(moved) == set(expected) and all(moved[k].dtype == np.float32 for k in moved)

    def same_rotation(a, b):
        return np.minimum(np.abs(a - b).max(-1), np.abs(a + b).max(-1)).max()

    assert np.abs(moved["body_pos"] - expected["body_pos"]).max() < 1e-5
    assert same_rotation(moved["body_rot"], expected["body_rot"]) < 1e-4
    assert np.abs(moved["body_vel"] - expected["body_vel"]).max() < 1e-3
    assert np.abs(moved["body_angvel"] - expected["body_angvel"]).max() < 1e-2
    q, qe = moved["joint_q"], expected["joint_q"]
    assert np.abs(q[:, :3] - qe[:, :3]).max() < 1e-5 and same_rotation(q[:, 3:7], qe[:, 3:7]) < 1e-4
    assert np.abs(q[:, 7:] - qe[:, 7:]).max() < 1e-3
    assert np.abs(moved["joint_qd"] - expected["joint_qd"]).max() < 1e-2
    assert np.abs(moved["body_pos"] - parts["body_pos"]).max() > 0.1  # it did move


def test_parallel_tries_keep_the_first_placement_in_order_that_is_accepted(policy):
    """Every placement is simulated in one pass; with tau just above the lowest error, the kept result is that
    placement's, moved back into the input's place, and the placements after it are not selected."""
    from morph_warp.pipeline.retry import refine_with_retries, retry_summary

    clip = _sample(40)
    rejected = refine_with_retries([clip], policy, retries=3, device="cpu", workers=1, tau_m=1e-4, mode="parallel")
    verdicts = rejected.stats["placement_verdicts"][0]
    assert rejected.stats["worlds"] == 4 and [v[0] for v in verdicts] == [False] * 4
    assert rejected.stats["retried_clips"] == [1, 1, 1] and rejected.stats["retry_accepted"] == [0, 0, 0]
    assert rejected.stats["retry_mode"] == "parallel" and rejected.settings["retry_mode"] == "parallel"
    assert rejected.clips[0].mpjpe_mm == verdicts[0][1] and "retry" not in rejected.clips[0].source
    errors = [v[1] for v in verdicts]
    best = int(np.argmin(errors))
    tau_mm = errors[best] + 0.5 * (min(e for e in errors if e > errors[best]) - errors[best])
    kept = refine_with_retries([clip], policy, retries=3, device="cpu", workers=1, tau_m=tau_mm / 1000.0,
                               mode="parallel")
    again = kept.stats["placement_verdicts"][0]
    assert [v[0] for v in again[:best + 1]] == [False] * best + [True] and again[best + 1:] == [None] * (3 - best)
    assert [v[1] for v in again[:best + 1]] == errors[:best + 1]  # the same simulations: tau only selects
    out = kept.clips[0]
    assert out.accepted and out.mpjpe_mm == errors[best]
    assert kept.stats["retried_clips"] == [1] * best and kept.stats["retry_accepted"] == [0] * (best - 1) + [1] * (best > 0)
    if best:
        assert out.source["retry"]["attempt"] == best and retry_summary(kept).startswith("retried rejected clips")
        assert out.source["retry"]["angle_rad"] == FloorMove.for_clip(clip, 0, best, 0).angle  # clip id 0, seed 0
    assert np.allclose(out.refined_joints[0], rejected.clips[0].refined_joints[0], atol=1e-3)  # moved back
    assert np.array_equal(out.input_joints, clip.joints)
    assert kept.simulated_seconds() == pytest.approx(4 * rejected.clips[0].simulated_frames / 30.0, rel=0.05)
    none = refine_with_retries([clip], policy, retries=3, device="cpu", workers=1, tau_m=0.0, mode="parallel")
    assert none.stats["worlds"] == 1 and none.stats["retried_clips"] == []


def test_a_clips_move_depends_on_its_id_not_on_the_clips_beside_it():
    clip = _sample(40)
    a = FloorMove.for_clip(clip, 3, 1, 7)
    assert a == FloorMove.for_clip(clip, 3, 1, 7) and a != FloorMove.for_clip(clip, 3, 1, 8)
    assert a != FloorMove.for_clip(clip, 3, 2, 7) and a != FloorMove.for_clip(clip, 4, 1, 7)


def test_retry_modes_and_placements():
    from morph_warp.errors import InputError
    from morph_warp.pipeline.retry import placements

    assert placements(2, "parallel", 0.5) == 3 and placements(2, "sequential", 0.5) == 1
    assert placements(2, "parallel", 0.0) == 1 and placements(0, "parallel", 0.5) == 1
    with pytest.raises(InputError, match="--retry-mode"):
        placements(1, "sideways", 0.5)


def test_refine_runs_parallel_tries_and_refuses_an_unknown_mode(tmp_path, capsys, tiny_checkpoint):
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["refine", SAMPLE, str(tmp_path / "out.npz"), "--checkpoint", str(tiny_checkpoint), "--retries", "2",
                     "--retry-mode", "parallel", "--json", str(tmp_path / "r.json")])
    assert code == 0
    assert "accepted 0 more (try 1: 0 of 1, try 2: 0 of 1)" in out.getvalue()
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["settings"]["retry_mode"] == "parallel" and report["simulation"]["retry_mode"] == "parallel"
    assert report["simulation"]["worlds"] == 3 and len(report["simulation"]["placement_verdicts"][0]) == 3
    capsys.readouterr()
    with pytest.raises(SystemExit) as stop:  # argparse's choices: its usage and one error line
        main(["refine", SAMPLE, str(tmp_path / "bad.npz"), "--retry-mode", "sideways"])
    err = capsys.readouterr().err.strip()
    assert stop.value.code == 2 and "--retry-mode" in err.splitlines()[-1]
    assert not (tmp_path / "bad.npz").exists()
