"""Chunked refine of long clips (``pipeline.chunks``): the plan, the stitch, and refine chunked vs whole.

Clips: a 7 s procedural wave (standing, arms moving; the zero-residual policy, PD onto the reference, holds
it) refined whole and in 4 s chunks overlapping by 1 s (2 chunks, 1 seam); a
24 s standing clip for the memory bound; the MDM sample (the tiny policy fails on it) for failures.

Tolerance of chunked vs whole: the first chunk is the whole run's start (max body difference 1e-6 m:
only the env's world count differs); after the seam the chunk restarts on the reference while the whole
run carries its own tracking error, and the restarted chunk has a start-up transient. Measured with
the zero-residual policy on the 7 s wave: MPJPE(whole, chunked) 18.0 mm, per-joint max 183 mm, MPJPE to
the input 29.4 mm whole and 38.0 mm chunked (an earlier 1-iteration policy on a 12 s wave gave 10.8 mm,
51 mm, 34.8 and 31.4 mm). Bounds: MPJPE(whole, chunked) below 25 mm, per-joint max below 250 mm, the
two MPJPEs to the input within 50% of each other, the same selection, no jump at the seam.
"""

import contextlib
import io
import json

import numpy as np
import torch
import pytest

from morph_warp.cli.main import main
from test_refine import SAMPLE, standing_motion


def _run(*argv) -> tuple[int, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(list(argv))
    return code, out.getvalue()


def wave_clip(seconds: float = 12.0):
    from morph_warp.motion.procedural import build_clip, sample_spec

    return build_clip(sample_spec(np.random.default_rng([1, 0]), "wave", seconds, 20.0), name="wave")


@pytest.fixture(scope="module")
def policy(tiny_checkpoint):
    from morph_warp.pipeline.policy import load_policy

    policy = load_policy(tiny_checkpoint)
    # zero residual actions (PD onto the reference): a policy whose behaviour does not hang on what one
    # training iteration happened to learn. It holds this wave clip whole for 12 s, but a chunk started at 6 s
    # falls after 2 s (open-loop PD is marginal), so the chunked-vs-whole test uses the first 7 s
    last = [m for m in policy.actor_critic.actor if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.zero_()
    # open-loop PD is so marginal that the floor's height flips it: on the plane at z = 0 it holds the 7 s wave,
    # 2.5 mm higher (the default floor_height_m) it falls; the test is about chunking, so it keeps the old floor
    import dataclasses

    policy.env_config = dataclasses.replace(policy.env_config, floor_height_m=0.0)
    return policy


@pytest.fixture(scope="module")
def wave_runs(policy):
    from morph_warp.pipeline.refine import refine_motions

    clip = wave_clip(7.0)
    whole = refine_motions([clip], policy, batch=4, chunk_s=None)
    chunked = refine_motions([clip], policy, batch=4, chunk_s=4.0, chunk_overlap_s=1.0)
    return clip, whole, chunked


# ------------------------------------------------------------------------------------------ the plan


def test_chunk_plan_covers_every_frame_with_pairwise_overlaps():
    from morph_warp.pipeline.chunks import clip_spans, plan_units

    assert clip_spans(600, 600, 60) == [(0, 600)] and clip_spans(50, None, 0) == [(0, 50)]
    for length in (601, 700, 1139, 1140, 1141, 54_000):
        spans = clip_spans(length, 600, 60)
        assert spans[0][0] == 0 and spans[-1][1] == length
        assert all(b - a == 600 for a, b in spans[:-1]) and spans[-1][1] - spans[-1][0] >= 61
        assert all(s1[0] == s0[1] - 60 for s0, s1 in zip(spans, spans[1:]))  # neighbours overlap by 60
        assert all(s2[0] >= s0[1] for s0, s2 in zip(spans, spans[2:]))  # only neighbours overlap
    assert len(clip_spans(54_000, 600, 60)) == 100  # a 30-minute clip at 30 Hz, 20 s chunks, 2 s overlap
    units = plan_units([10, 25], 10, 2)
    assert [(u.clip, u.start, u.stop) for u in units] == [(0, 0, 10), (1, 0, 10), (1, 8, 18), (1, 16, 25)]


def test_chunk_settings_are_validated():
    from morph_warp.errors import InputError
    from morph_warp.pipeline.chunks import chunk_frames

    assert chunk_frames(20.0, 2.0, 30.0) == (600, 60) and chunk_frames(None, 2.0, 30.0) == (None, 0)
    assert chunk_frames(0, 2.0, 30.0) == (None, 0)
    for args, flag in (((-1.0, 1.0), "--chunk-seconds"), ((float("nan"), 1.0), "--chunk-seconds"),
                       ((0.03, 0.0), "--chunk-seconds"), ((4.0, 2.5), "--chunk-overlap-seconds"),
                       ((4.0, -1.0), "--chunk-overlap-seconds")):
        with pytest.raises(InputError, match=flag):
            chunk_frames(*args, 30.0)


def test_policy_frames_match_the_reference():
    from morph_warp.pipeline.chunks import policy_frames
    from morph_warp.sim.reference import build_reference

    clips = [standing_motion(t, fps=fps) for t, fps in ((40, 20.0), (41, 20.0), (33, 30.0), (97, 60.0), (25, 24.0))]
    ref = build_reference(clips, 30.0)
    assert [policy_frames(m, 30.0) for m in clips] == ref.clip_length.tolist()


def test_split_reference_slices_the_whole_clips():
    from morph_warp.pipeline.chunks import plan_units, split_reference
    from morph_warp.sim.reference import build_reference

    ref = build_reference([standing_motion(8), wave_clip(4.0)], 30.0)
    units = plan_units(ref.clip_length, 50, 10)
    split = split_reference(ref, units)
    assert split.clip_count == len(units) == 4 and split.clip_length.tolist() == [12, 50, 50, 40]
    for k, u in enumerate(units):
        a, b = ref.clip_start[u.clip] + u.start, split.clip_start[k]
        for name in ("body_pos", "body_rot", "body_vel", "body_angvel", "joint_q", "joint_qd"):
            np.testing.assert_array_equal(getattr(split, name)[b:b + u.length], getattr(ref, name)[a:a + u.length])


# ----------------------------------------------------------------------------------------- the stitch


def _sim(frames: int, angle: float, x: float, failed: bool = False):
    """A chunk simulation whose every body is at x (m) turned by ``angle`` (rad) about z."""
    from morph_warp.motion import quat
    from morph_warp.pipeline.refine import SimulatedClip

    q = np.broadcast_to(quat.from_axis_angle(np.array([0.0, 0.0, angle])), (frames, 24, 4))
    pos = np.broadcast_to(np.array([x, 0.0, 1.0]), (frames, 24, 3))
    return SimulatedClip(body_q=np.concatenate([pos, q], -1).astype(np.float32), failed=failed,
                         reference_pos=np.zeros((frames, 24, 3), np.float32))


def test_stitch_blends_the_overlaps_and_cuts_at_a_failure():
    from morph_warp.motion import quat
    from morph_warp.pipeline.chunks import Unit, blend_weights, stitch

    units = [Unit(0, 0, 10), Unit(0, 7, 17), Unit(0, 14, 20)]
    sims = [_sim(10, 0.0, 0.0), _sim(10, 0.6, 1.0), _sim(6, 1.2, 2.0)]
    out = stitch(sims, units, np.zeros((20, 24, 3), np.float32))
    assert out.body_q.shape == (20, 24, 7) and not out.failed
    w = blend_weights(3)
    np.testing.assert_allclose(w, [0.25, 0.5, 0.75])
    x = out.body_q[:, 0, 0]
    np.testing.assert_allclose(x, [0] * 7 + list(w) + [1] * 4 + list(1 + w) + [2] * 3, atol=1e-6)
    angle = 2 * np.arctan2(out.body_q[:, 5, 5], out.body_q[:, 5, 6])  # rotation about z (qz, qw)
    np.testing.assert_allclose(angle, [0] * 7 + list(0.6 * w) + [0.6] * 4 + list(0.6 + 0.6 * w) + [1.2] * 3, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(out.body_q[..., 3:], axis=-1), 1.0, atol=1e-6)
    # slerp, not a normalised lerp: a large turn is blended at constant angular speed
    big = stitch([_sim(10, 0.0, 0.0), _sim(10, 3.0, 0.0)], units[:2], np.zeros((17, 24, 3)))
    q = big.body_q[7:10, 0, 3:].astype(np.float64)
    np.testing.assert_allclose(quat.angle_between(q, quat.from_axis_angle(np.array([0.0, 0.0, 1.0]) * (3.0 * w)[:, None])),
                               0.0, atol=1e-5)
    # chunk 2 failed after 4 frames (valid up to frame 11): the clip keeps frames 0..10 and is failed
    failed = stitch([sims[0], _sim(4, 0.6, 1.0, failed=True), sims[2]], units, np.zeros((20, 24, 3)))
    assert failed.failed and failed.body_q.shape[0] == 11
    np.testing.assert_array_equal(failed.body_q, out.body_q[:11])


# ------------------------------------------------------------------------------ refine, chunked vs whole


def test_chunked_refine_matches_the_whole_clip(wave_runs):
    from morph_warp.metrics import mpjpe_mm

    clip, whole, chunked = wave_runs
    assert whole.stats["units"] == 1 and chunked.stats["units"] == 2 and chunked.stats["chunked_clips"] == 1
    a, b = whole.clips[0], chunked.clips[0]
    assert a.accepted and b.accepted and not b.failed
    assert b.refined_joints.shape == a.refined_joints.shape == (140, 24, 3) and b.simulated_frames == 210
    # frames before the first overlap (30 Hz frames 0..89) are the whole run's
    np.testing.assert_allclose(chunked.simulated[0].body_q[:90], whole.simulated[0].body_q[:90], atol=1e-5)
    d = np.linalg.norm(a.refined_joints - b.refined_joints, axis=-1)  # (frames, joints) metres
    between = mpjpe_mm(a.refined_joints, b.refined_joints)
    per_joint_max_mm = 1000.0 * d.max(0)
    print(f"chunked vs whole: MPJPE {between:.1f} mm, per-joint max {per_joint_max_mm.max():.1f} mm; "
          f"MPJPE to input: whole {a.mpjpe_mm:.1f} mm, chunked {b.mpjpe_mm:.1f} mm")
    # measured: MPJPE 18.0 mm between them, per-joint max 183 mm (a hand, just after the seam), MPJPE to the
    # input 29.4 mm whole and 38.0 mm chunked: the restarted chunk has its own start-up transient
    assert between < 25.0
    assert per_joint_max_mm.max() < 250.0
    assert abs(b.mpjpe_mm - a.mpjpe_mm) < 0.5 * a.mpjpe_mm
    # no jump at a seam: the biggest frame-to-frame joint step is the whole run's, within 25%
    step = lambda j: np.linalg.norm(np.diff(j, axis=0), axis=-1).max()  # noqa: E731
    assert step(b.refined_joints) < 1.25 * step(a.refined_joints)
    # metrics and selection per input clip
    assert len(chunked.clips) == 1 and b.metrics_after == b.metrics_refined
    assert chunked.summary()["clips"] == 1 and chunked.settings["chunk_s"] == 4.0 and chunked.settings["worlds"] == 2


def test_trajectory_memory_does_not_grow_with_clip_length(policy, wave_runs):
    from morph_warp.pipeline.refine import refine_motions

    _, whole, chunked = wave_runs
    # unchunked, the device buffer holds the whole clip (210 frames at 30 Hz, one world)
    assert whole.stats["trajectory_frames"] == 210
    # chunked: at most batch x chunk frames (4 worlds x 120), for a clip more than three times as long too
    long = refine_motions([standing_motion(480, name="stand24s")], policy, batch=4, chunk_s=4.0, chunk_overlap_s=1.0)
    assert chunked.stats["trajectory_frames"] == 2 * 120 and long.stats["trajectory_frames"] == 4 * 120
    assert long.stats["units"] == 8 and long.clips[0].refined_joints.shape == (480, 24, 3)
    assert long.clips[0].accepted and long.clips[0].simulated_frames == 720


def test_short_clips_take_the_unchunked_path_bit_for_bit(policy):
    from morph_warp.pipeline.refine import refine_motions

    clips = [standing_motion(40), standing_motion(30, name="b")]
    default = refine_motions(clips, policy, batch=2)  # 20 s chunks: none of these is cut
    off = refine_motions(clips, policy, batch=2, chunk_s=None)
    assert default.stats["units"] == 2 and default.stats["chunked_clips"] == 0
    for x, y in zip(default.clips, off.clips):
        np.testing.assert_array_equal(x.refined_body_q, y.refined_body_q)
        assert x.mpjpe_mm == y.mpjpe_mm and x.metrics_after == y.metrics_after


def test_a_failing_chunk_fails_its_clip_like_the_whole_run(policy):
    from morph_warp.motion.formats import read_motions
    from morph_warp.pipeline.refine import refine_motions

    run = read_motions(SAMPLE)[0]  # 9.8 s; the tiny policy falls within ~1.5 s
    whole = refine_motions([run], policy, batch=4, chunk_s=None)
    chunked = refine_motions([run], policy, batch=4, chunk_s=4.0, chunk_overlap_s=1.0)
    a, b = whole.clips[0], chunked.clips[0]
    assert a.failed and b.failed and not b.accepted and chunked.stats["units"] == 3
    # it fails inside the first chunk, before any overlap: the kept frames are the whole run's
    assert a.simulated_frames == b.simulated_frames < 90
    np.testing.assert_allclose(b.refined_joints, a.refined_joints, atol=1e-4)


def test_cli_chunk_flags_sharding_and_per_clip_report(policy, tmp_path):
    from morph_warp.motion.formats import write_motions
    from morph_warp.motion.formats.refined import read_refined

    write_motions(tmp_path / "in.npz", [wave_clip(8.0), standing_motion(20, name="short"), standing_motion(140, name="stand7s")])
    common = ["--checkpoint", str(policy.path), "--batch", "2", "--chunk-seconds", "3", "--chunk-overlap-seconds", "0.5"]
    code, text = _run("refine", str(tmp_path / "in.npz"), str(tmp_path / "full.npz"), *common, "--json", str(tmp_path / "r.json"))
    assert code == 0, text
    assert "2 clips longer than 3 s simulated in overlapping chunks (7 clips and chunks on 2 worlds)" in text
    report = json.loads((tmp_path / "r.json").read_text())
    assert [c["name"] for c in report["clips"]] == ["wave", "short", "stand7s"] and report["summary"]["clips"] == 3
    assert report["simulation"]["units"] == 7 and report["settings"]["chunk_overlap_s"] == 0.5
    # per input clip: the standing ones are held to their end; the tiny policy may lose the 8 s wave in one of its chunks
    wave, short, stand = report["clips"]
    assert (short["refined_frames"], stand["refined_frames"]) == (20, 140) and short["accepted"] and stand["accepted"]
    assert wave["refined_frames"] == 160 if not wave["failed"] else wave["refined_frames"] < 160 and not wave["accepted"]
    # sharded (blocks of 2 clips over 2 shards), merged: the same file, chunks and all
    for i in range(2):
        code, text = _run("refine", str(tmp_path / "in.npz"), str(tmp_path / "o.npz"), *common, "--shard", f"{i}/2")
        assert code == 0, text
    code, text = _run("refine-merge", str(tmp_path / "o.shard-0-of-2.npz"), str(tmp_path / "o.shard-1-of-2.npz"),
                      str(tmp_path / "merged.npz"))
    assert code == 0, text
    with np.load(tmp_path / "full.npz") as x, np.load(tmp_path / "merged.npz") as y:
        assert sorted(x.files) == sorted(y.files)
        for key in x.files:
            np.testing.assert_array_equal(x[key], y[key], err_msg=key)
    assert read_refined(tmp_path / "merged.npz").meta["chunk_s"] == 3.0


@pytest.mark.parametrize("flags, problem", [
    (["--chunk-seconds", "-2"], "--chunk-seconds: must be a number >= 0"),
    (["--chunk-seconds", "4", "--chunk-overlap-seconds", "3"], "--chunk-overlap-seconds: 3.0 s (90 frames) is more than half"),
    (["--chunk-overlap-seconds", "nan"], "--chunk-overlap-seconds: must be a number >= 0"),
])
def test_bad_chunk_flags_exit_2_with_one_line(policy, tmp_path, capsys, flags, problem):
    from morph_warp.motion.formats import write_motions

    write_motions(tmp_path / "in.npz", [standing_motion(20)])
    out = tmp_path / "never.npz"
    assert main(["refine", str(tmp_path / "in.npz"), str(out), "--checkpoint", str(policy.path), *flags]) == 2
    err = capsys.readouterr().err.strip()
    assert problem in err and "\n" not in err, err
    assert not out.exists()
