"""The imitation environment on CPU: contract, termination, standing, masked resets."""

import numpy as np
import pytest
import torch
import warp as wp

from morph_warp.motion import quat
from morph_warp.motion.kinematics import forward_kinematics
from morph_warp.motion.motion import Motion
from morph_warp.sim.env import EnvConfig, ImitationEnv
from morph_warp.sim.reference import build_reference

wp.config.enable_backward = False
wp.config.log_level = wp.LOG_WARNING


def standing_clip(frames=60, fps=30.0, jump_at=None):
    from morph_warp.sim.humanoid import load_humanoid_spec
    from morph_warp.sim.humanoid_asset import standing_root_position
    from morph_warp.motion.body_shapes import smpl_body_shapes

    spec = load_humanoid_spec()
    root = np.tile(standing_root_position(smpl_body_shapes(), spec.skeleton()), (frames, 1))
    if jump_at is not None:
        root[jump_at:, 0] += 1.0
    rot = quat.identity((frames, 24))
    _, joints = forward_kinematics(rot, root)
    return Motion(joints=joints, fps=fps, rotations=rot, root_translation=root, name="stand")


@pytest.fixture(scope="module")
def env():
    from morph_warp.assets import asset_path
    from morph_warp.motion.formats import read_motions

    clips = read_motions(asset_path("samples/run_in_circle_results.npy")) + [standing_clip()]
    e = ImitationEnv(build_reference(clips, 30.0), EnvConfig(world_count=4, seed=1, first_frame_share=0.0), device="cpu")
    e.reset()
    return e


def test_contract_shapes_finite_and_in_range(env):
    assert env.obs.shape == (4, env.observation_size)
    assert env.actions.shape == (4, 69)
    for _ in range(5):
        obs, rew, done = env.step(torch.zeros(4, 69))
        assert torch.isfinite(obs).all() and torch.isfinite(rew).all()
        assert torch.isfinite(env.terms).all()
        assert ((env.terms[:, :4] >= 0) & (env.terms[:, :4] <= 1)).all()
        assert (env.terms[:, 4] <= 0).all()
        assert ((env.terms[:, 5] >= 0) & (env.terms[:, 5] <= 1)).all()
        assert done.dtype == torch.int32 and rew.shape == (4,)


def test_masked_reset_touches_only_those_worlds(env):
    env.step(torch.zeros(4, 69))
    q_before = env.state.joint_q.numpy().reshape(4, -1).copy()
    obs_before = env.obs.clone()
    env.reset_worlds(np.array([0, 1, 0, 0]))
    q_after = env.state.joint_q.numpy().reshape(4, -1)
    np.testing.assert_array_equal(q_after[[0, 2, 3]], q_before[[0, 2, 3]])
    torch.testing.assert_close(env.obs[[0, 2, 3]], obs_before[[0, 2, 3]])
    ref_q = env.reference.joint_q[env.frame[1].item()]
    np.testing.assert_allclose(q_after[1], ref_q, atol=1e-6)


def test_first_frame_share_starts_episodes_at_their_clip_start(env):
    starts = env.reference.clip_start
    everyone = np.ones(4, np.int32)
    drawn = []
    for _ in range(4):  # the fixture's share 0: uniform starts
        env.reset_worlds(everyone)
        drawn.append(env.frame.numpy() - starts[env.world_clip.numpy()])
    assert np.any(np.concatenate(drawn) > 0)
    env.config.first_frame_share = 1.0
    try:
        for _ in range(3):
            env.reset_worlds(everyone)
            np.testing.assert_array_equal(env.frame.numpy(), starts[env.world_clip.numpy()])
    finally:
        env.config.first_frame_share = 0.0


def test_clip_scale_weights_the_draws_and_is_checked(env):
    """A scale of 1 : 1000 puts (nearly) every draw on the second clip; the fixture's unscaled env draws both."""
    scaled = ImitationEnv(env.reference, EnvConfig(world_count=16, seed=2), device="cpu", clip_scale=[1.0, 1000.0])
    counts = np.zeros(2)
    for _ in range(5):
        scaled.reset()
        counts += np.bincount(scaled.world_clip.numpy(), minlength=2)
    assert counts[1] >= 77, counts  # expected 0.08 of the 80 draws on clip 0; P(4 or more) < 1e-4
    drawn = set()
    for _ in range(6):
        env.reset_worlds(np.ones(4, np.int32))
        drawn |= set(env.world_clip.numpy().tolist())
    assert drawn == {0, 1}
    for bad in ([1.0], [1.0, 0.0], [1.0, np.nan]):
        with pytest.raises(ValueError, match="clip_scale"):
            ImitationEnv(env.reference, EnvConfig(world_count=2), device="cpu", clip_scale=bad)


def test_standing_reference_is_held_and_a_jump_terminates():
    clips = [standing_clip(), standing_clip(jump_at=10)]
    e = ImitationEnv(build_reference(clips, 30.0), EnvConfig(world_count=2, random_start=False, hard_negative=False), device="cpu")
    e.reset()
    # steer the hard-negative draw: world 0 gets the standing clip, world 1 the jumping one
    for w, weights in ((0, [1.0, 0.0]), (1, [0.0, 1.0])):
        e.weights.copy_(torch.tensor(weights))
        mask = np.zeros(2, int)
        mask[w] = 1
        e.reset_worlds(mask)
    assert e.world_clip.tolist() == [0, 1] and e.frame.tolist() == e.reference.clip_start.tolist()
    worst, terminated_at, slip = 0.0, None, []
    for step in range(30):
        e.step(torch.zeros(2, 69))
        worst = max(worst, float(e.mpjpe[0]))
        slip.append(float(e.terms[0, e.term_names.index("slip")]))
        if terminated_at is None and int(e.terminated[1]):
            terminated_at = step
    assert worst < 0.05, f"standing MPJPE reached {worst * 1000:.1f} mm"
    assert terminated_at is not None and terminated_at <= 10
    # the standing feet touch the floor (a term below 1) and hardly slide: under 2 cm/s after the start settles
    assert max(slip) < 1.0 and min(slip[3:]) > np.exp(-5.0 * 0.02), slip


def test_the_raised_floor_makes_a_resting_body_touch_z_0():
    """Soft contacts: on the plane at z = 0 a standing humanoid sinks into it; raising the plane by floor_height_m
    lifts the resting body by as much and changes nothing else (zero residual actions, the last 10 of 30 steps).
    Flat on both feet it sinks less (0.7 mm) than the refined motions' feet do (2.5 mm on average, which is where
    the default comes from: see the field's docstring)."""
    from morph_warp.motion.body_shapes import smpl_body_shapes
    from morph_warp.motion.surface import lowest_height

    rest = {}
    for height in (0.0, EnvConfig().floor_height_m):
        e = ImitationEnv(build_reference([standing_clip()], 30.0),
                         EnvConfig(world_count=1, auto_reset=False, floor_height_m=height), device="cpu")
        e.start_clips(np.zeros(1, np.int32))
        heights = []
        for _ in range(30):
            e.step(torch.zeros(1, 69))
            heights.append(lowest_height(smpl_body_shapes(), e.state.body_q.numpy().reshape(1, -1, 7))[0])
        rest[height] = float(np.mean(heights[-10:]))
    low, raised = rest.values()
    assert -0.003 < low < -0.0002, f"on the plane at 0 the body rests at {low * 1000:.2f} mm"
    assert raised - low == pytest.approx(EnvConfig().floor_height_m, abs=2e-4)


def test_a_stiffer_contact_with_more_substeps_sinks_a_standing_body_less():
    """On the plane at 0, zero residual actions: the default contact (t = 0.02 s at 120 Hz) lets the standing body sink
    0.73 mm; t = 1/120 s at 240 Hz (--env.contact-timeconst-s 0.0083 --env.substeps 4), which MuJoCo does not
    raise, 0.19 mm (measured 2026-12-22; 0.65 mm with the default contact at 240 Hz, 0.58 mm with t = 1/60 s at 120 Hz)."""
    from morph_warp.motion.body_shapes import smpl_body_shapes
    from morph_warp.motion.surface import lowest_height

    depth = {}
    for t, substeps in ((0.02, 2), (1.0 / 120.0, 4)):
        e = ImitationEnv(build_reference([standing_clip()], 30.0),
                         EnvConfig(world_count=1, auto_reset=False, floor_height_m=0.0, contact_timeconst_s=t,
                                   substeps=substeps), device="cpu")
        e.start_clips(np.zeros(1, np.int32))
        heights = []
        for _ in range(30):
            e.step(torch.zeros(1, 69))
            heights.append(lowest_height(smpl_body_shapes(), e.state.body_q.numpy().reshape(1, -1, 7))[0])
        depth[t] = -float(np.mean(heights[-10:]))
    soft, stiff = depth.values()
    assert 0.0002 < soft < 0.003, f"default contact: {soft * 1000:.2f} mm deep"
    assert 0.0 <= stiff < soft / 3, f"stiff contact: {stiff * 1000:.2f} mm deep, default {soft * 1000:.2f} mm"


def test_pose_features_match_the_observation_slice(env):
    from morph_warp.sim.features import pose_feature_slice, pose_features_numpy

    q = env.state.body_q.numpy().reshape(4, 24, 7)
    feats = pose_features_numpy(q[..., :3], q[..., 3:])
    np.testing.assert_allclose(env.obs[:, pose_feature_slice(24)].numpy(), feats, atol=1e-5)


def test_start_clips_without_auto_reset_holds_at_the_clip_end():
    clips = [standing_clip(frames=6), standing_clip(frames=12)]
    e = ImitationEnv(build_reference(clips, 30.0), EnvConfig(world_count=2, auto_reset=False, hard_negative=False), device="cpu")
    e.start_clips(np.array([1, 0]))
    starts = e.reference.clip_start
    assert e.world_clip.tolist() == [1, 0] and e.frame.tolist() == [int(starts[1]), int(starts[0])]
    for _ in range(8):
        e.step(torch.zeros(2, 69))
    # world 1 (6 frames) reached its end on step 5 and stays there, truncated, without a reset
    assert e.frame.tolist() == [int(starts[1]) + 8, int(starts[0]) + 5]
    assert e.truncated.tolist() == [0, 1] and e.world_clip.tolist() == [1, 0]


@pytest.mark.parametrize("ground", [True, False])
def test_reset_of_a_sunken_reference_puts_the_body_on_the_floor(ground):
    from morph_warp.motion.body_shapes import smpl_body_shapes
    from morph_warp.motion.surface import lowest_height

    clip = standing_clip(frames=10)
    sunk = Motion(joints=clip.joints - [0.0, 0.0, 0.1], fps=clip.fps, rotations=clip.rotations,
                  root_translation=clip.root_translation - [0.0, 0.0, 0.1], name="sunk")
    ref = build_reference([sunk], 30.0)
    e = ImitationEnv(ref, EnvConfig(world_count=2, ground_resets=ground, ground_reference=False, auto_reset=False), device="cpu")
    e.start_clips(np.zeros(2, np.int32))
    body_q = e.state.body_q.numpy().reshape(2, -1, 7)
    h_ref = lowest_height(smpl_body_shapes(), np.concatenate([ref.body_pos[:1], ref.body_rot[:1]], -1))[0]
    h_sim = lowest_height(smpl_body_shapes(), body_q)
    assert h_ref == pytest.approx(-0.1, abs=2e-3)
    np.testing.assert_allclose(h_sim, 0.0 if ground else h_ref, atol=1e-4)


def test_reset_of_a_floating_reference_is_not_lowered():
    from morph_warp.motion.body_shapes import smpl_body_shapes
    from morph_warp.motion.surface import lowest_height

    clip = standing_clip(frames=10)
    up = Motion(joints=clip.joints + [0.0, 0.0, 0.2], fps=clip.fps, rotations=clip.rotations,
                root_translation=clip.root_translation + [0.0, 0.0, 0.2], name="floating")
    e = ImitationEnv(build_reference([up], 30.0), EnvConfig(world_count=2, auto_reset=False, ground_reference=False), device="cpu")
    e.start_clips(np.zeros(2, np.int32))
    np.testing.assert_allclose(lowest_height(smpl_body_shapes(), e.state.body_q.numpy().reshape(2, -1, 7)), 0.2, atol=2e-3)


def test_reset_lift_fits_the_clipped_pose_the_world_gets():
    """Both knees bent 1.1 rad backwards (past their -0.1 rad limit), the reference's feet on the floor: the reset
    clips the knees straight, which puts the feet 18 cm under the floor unless the lift is that of the clipped pose."""
    from morph_warp.motion.body_shapes import smpl_body_shapes
    from morph_warp.motion.joint_coords import default_hinge_limits, joint_q_to_local_rotations
    from morph_warp.motion.surface import lowest_height

    clip = standing_clip(frames=10)
    q = np.zeros((10, 76))
    q[:, :3], q[:, 6] = clip.root_translation, 1.0
    knees = [7 + 3 * (j - 1) for j in (4, 5)]  # first hinge (flexion) of SMPL joints 4 and 5
    assert (default_hinge_limits()[[3, 4], 0, 0] > -1.1).all()
    q[:, knees] = -1.1
    rot, root = joint_q_to_local_rotations(q)
    g, p = forward_kinematics(rot, root)
    root[:, 2] -= lowest_height(smpl_body_shapes(), np.concatenate([p, g], -1))[0]
    bent = Motion(joints=forward_kinematics(rot, root)[1], fps=clip.fps, rotations=rot, root_translation=root, name="bent")
    e = ImitationEnv(build_reference([bent], 30.0), EnvConfig(world_count=2, ground_reference=False, auto_reset=False),
                     device="cpu")
    e.start_clips(np.zeros(2, np.int32))
    q_sim = e.state.joint_q.numpy().reshape(2, -1)
    np.testing.assert_allclose(q_sim[:, knees], -0.1, atol=1e-5)  # clipped straight
    assert e.ref_lift.numpy()[0] > 0.15
    np.testing.assert_allclose(lowest_height(smpl_body_shapes(), e.state.body_q.numpy().reshape(2, -1, 7)), 0.0, atol=1e-4)


def _shifted_clip(clip, dz, name):
    dz = np.asarray(dz, np.float64).reshape(-1, 1)
    return Motion(joints=clip.joints + np.concatenate([np.zeros((len(dz), 2)), dz], 1)[:, None], fps=clip.fps,
                  rotations=clip.rotations, root_translation=clip.root_translation + np.concatenate([np.zeros((len(dz), 2)), dz], 1),
                  name=name)


def test_grounded_reference_neither_sinks_nor_hovers_but_keeps_a_jump():
    """ground_reference: frames under the floor are raised onto it, a clip that hovers for longer than the window is
    lowered onto it, a short flight (a jump) keeps its height; vertical velocities follow the shifted heights."""
    from morph_warp.sim.env import lowest_heights

    clip = standing_clip(frames=60)  # 2 s
    jump = np.zeros(60)
    jump[20:32] = 0.15 * np.sin(np.linspace(0.0, np.pi, 12))  # 0.4 s in the air
    clips = [_shifted_clip(clip, np.full(60, -0.1), "sunk"), _shifted_clip(clip, np.full(60, 0.2), "hover"),
             _shifted_clip(clip, jump, "jump")]
    ref = build_reference(clips, 30.0)
    raw = lowest_heights(ref)
    e = ImitationEnv(ref, EnvConfig(world_count=3, auto_reset=False, hard_negative=False), device="cpu")
    h = lowest_heights(e.reference)
    s = ref.clip_start
    np.testing.assert_allclose(raw[s[0]:s[0] + 60], -0.1 + raw[s[2]], atol=2e-3)  # the inputs as built
    np.testing.assert_allclose(h[s[0]:s[0] + 60], 0.0, atol=1e-4)
    np.testing.assert_allclose(h[s[1]:s[1] + 60], 0.0, atol=1e-4)
    np.testing.assert_allclose(h[s[2]:s[2] + 60], raw[s[2]:s[2] + 60], atol=1e-6)  # the jump is left alone
    assert h[s[2] + 26] > 0.1
    vz = np.gradient(e.reference.body_pos[s[1]:s[1] + 60, :, 2], axis=0) * 30.0
    np.testing.assert_allclose(e.reference.body_vel[s[1]:s[1] + 60, :, 2], vz, atol=1e-4)
    np.testing.assert_allclose(e.reference.joint_q[s[0]:s[0] + 60, 2] - ref.joint_q[s[0]:s[0] + 60, 2], 0.1, atol=2e-3)
    e.start_clips(np.arange(3, dtype=np.int32))  # the starts stand on the floor without a lift
    assert np.abs(e.ref_lift.numpy()).max() < 1e-4


def test_ground_offsets_window_zero_lowers_nothing():
    from types import SimpleNamespace

    from morph_warp.sim.reference import ground_offsets

    ref = SimpleNamespace(fps=30.0, frame_count=6, clip_start=np.array([0, 3]), clip_length=np.array([3, 3]))
    heights = np.array([-0.05, 0.2, 0.3, 0.1, 0.1, 0.1])
    np.testing.assert_allclose(ground_offsets(ref, heights, 0.0), [0.05, 0, 0, 0, 0, 0], atol=1e-7)
    # a window covering each clip: a clip in the air throughout is lowered by its least height; the other is not
    np.testing.assert_allclose(ground_offsets(ref, heights, 0.2), [0.05, 0, 0, -0.1, -0.1, -0.1], atol=1e-7)


def test_reset_states_and_targets_respect_the_joint_limits(env):
    from morph_warp.motion.joint_coords import default_hinge_limits

    lay = env.layout
    limits = default_hinge_limits().reshape(-1, 2)
    np.testing.assert_allclose(lay.hinge_lower, limits[:, 0], atol=1e-6)  # the decomposition fits the asset's limits
    np.testing.assert_allclose(lay.hinge_upper, limits[:, 1], atol=1e-6)
    q = env.ref_q.numpy().reshape(env.reference.frame_count, -1)[:, lay.hinge_coord_start:]
    assert ((q >= lay.hinge_lower - 1e-6) & (q <= lay.hinge_upper + 1e-6)).all()
    raw = env.reference.joint_q[:, 7:]
    assert ((raw < lay.hinge_lower - 0.05) | (raw > lay.hinge_upper + 0.05)).any(), "the sample clip needs the clamp"


def test_reset_hinge_rates_are_clipped(env):
    lay = env.layout
    qd = env.ref_qd.numpy().reshape(env.reference.frame_count, -1)
    limit = env.config.reset_max_hinge_rate
    assert np.abs(qd[:, lay.hinge_dof_start:]).max() <= limit + 1e-5
    raw = env.reference.joint_qd
    np.testing.assert_array_equal(qd[:, :lay.hinge_dof_start], raw[:, :lay.hinge_dof_start].astype(np.float32))
    inside = np.abs(raw[:, lay.hinge_dof_start:]) < limit
    np.testing.assert_array_equal(qd[:, lay.hinge_dof_start:][inside], raw[:, lay.hinge_dof_start:][inside].astype(np.float32))


def test_solver_overflow_is_counted_not_printed(capfd):
    """A constraint capacity far too small for the contacts (njmax 2) overflows every step; MuJoCo Warp's
    per-world print is off and ``take_overflow_steps`` counts the world-steps instead, once."""
    ref = build_reference([standing_clip(20)], 30.0)
    small = ImitationEnv(ref, EnvConfig(world_count=2, random_start=False, hard_negative=False,
                                        solver_options={"njmax": 2, "nconmax": 2}), device="cpu")
    small.reset()
    small.take_overflow_steps()
    capfd.readouterr()
    for _ in range(3):
        small.step(torch.zeros_like(small.actions))
    assert small.take_overflow_steps() == 6  # 2 worlds x 3 steps
    assert small.take_overflow_steps() == 0
    assert "overflow" not in capfd.readouterr().out


def test_a_bound_on_the_worst_body_terminates_what_the_mean_lets_run():
    """An arm that swings away at frame 10 keeps the mean body error (MPJPE) far under max_mpjpe_m, so the
    episode runs on; with max_body_error_m the world is terminated when the hand's error passes the bound."""
    clip = standing_clip()
    clip.rotations[10:, 16] = quat.from_axis_angle(np.array([0.0, 0.0, np.deg2rad(80.0)]))  # left shoulder about +Z
    _, clip.joints = forward_kinematics(clip.rotations, clip.root_translation)
    reference = build_reference([clip], 30.0)
    ended = {}
    for bound in (None, 0.2):
        e = ImitationEnv(reference, EnvConfig(world_count=1, random_start=False, hard_negative=False, max_body_error_m=bound),
                         device="cpu")
        e.reset()
        worst_mean, ended[bound] = 0.0, None
        for step in range(20):
            e.step(torch.zeros(1, 69))
            worst_mean = max(worst_mean, float(e.mpjpe[0]))
            if int(e.terminated[0]):
                ended[bound] = step
                break
        assert worst_mean < 0.2
    assert ended[None] is None
    assert ended[0.2] is not None and 8 <= ended[0.2] <= 11


def test_judging_about_the_root_lets_a_humanoid_trail_a_gliding_reference():
    """A reference that stands for 10 frames and then glides at 1 m/s in its standing pose: the humanoid standing
    still with zero actions falls 0.5 m behind about 15 steps later and the paper's rule ends it there; with
    ``max_root_drift_m`` 1.0 its pose is judged about the root (a standing pose, still close) and the episode runs
    until the pelvis trails by 1 m, about 15 steps more."""
    clip = standing_clip(frames=70)
    glide = np.maximum(np.arange(70) - 10, 0)[:, None] * np.array([1.0 / 30.0, 0.0, 0.0])
    clip = Motion(joints=clip.joints + glide[:, None], fps=30.0, rotations=clip.rotations,
                  root_translation=clip.root_translation + glide, name="glide")
    reference = build_reference([clip], 30.0)
    ended = {}
    for drift in (None, 1.0):
        e = ImitationEnv(reference, EnvConfig(world_count=1, random_start=False, hard_negative=False, auto_reset=False,
                                              max_root_drift_m=drift), device="cpu")
        e.reset()
        for step in range(60):
            e.step(torch.zeros(1, 69))
            if int(e.terminated[0]):
                ended[drift] = (step, float(e.mpjpe[0]))
                break
    assert 21 <= ended[None][0] <= 27 and ended[None][1] > 0.5
    assert 36 <= ended[1.0][0] <= 42 and ended[1.0][1] > 0.95  # the MPJPE reported is the global one


def test_reference_slip_gate_reads_the_references_stance():
    """``slip_gate='reference'``: the stance table marks every foot shape of a standing reference and none of the
    same reference 10 cm up (not grounded here); the term of zero actions on the standing clip stays near 1, and on
    the hovering one, whose humanoid falls onto the floor and stands, it is exactly 1 (nothing to count)."""
    up = standing_clip(frames=20)
    up = Motion(joints=up.joints + [0, 0, 0.1], fps=30.0, rotations=up.rotations,
                root_translation=up.root_translation + [0, 0, 0.1], name="hover")
    reference = build_reference([standing_clip(frames=20), up], 30.0)
    e = ImitationEnv(reference, EnvConfig(world_count=2, random_start=False, hard_negative=False, auto_reset=False,
                                          slip_gate="reference", ground_reference=False), device="cpu")
    stance = e._stance.numpy()
    assert stance.shape == (40, 4)
    assert stance[:20].all() and not stance[20:].any()
    e.weights.copy_(torch.tensor([1.0, 0.0]))
    e.reset_worlds(np.array([1, 0]))
    e.weights.copy_(torch.tensor([0.0, 1.0]))
    e.reset_worlds(np.array([0, 1]))
    assert e.world_clip.tolist() == [0, 1]
    slip = []
    for _ in range(8):
        e.step(torch.zeros(2, 69))
        slip.append(e.terms[:, e.term_names.index("slip")].numpy().copy())
    slip = np.array(slip)
    assert (slip[:, 1] == 1.0).all() and slip[3:, 0].min() > np.exp(-5.0 * 0.02) and slip[:, 0].min() < 1.0, slip


def test_velocity_feedforward_targets_the_reference_rates():
    """With ``velocity_feedforward`` each step's drives aim at the reference hinge rates of the frame the step
    ends on (the position targets' frame); without it the velocity targets stay 0."""
    from morph_warp.assets import asset_path
    from morph_warp.motion.formats import read_motions

    reference = build_reference(read_motions(asset_path("samples/run_in_circle_results.npy"))[:1], 30.0)
    for on in (False, True):
        e = ImitationEnv(reference, EnvConfig(world_count=2, random_start=False, hard_negative=False, auto_reset=False,
                                              velocity_feedforward=on), device="cpu")
        e.reset()
        lay = e.layout
        rates = e.ref_qd.numpy().reshape(reference.frame_count, -1)
        for _ in range(3):
            e.step(torch.zeros_like(e.actions))
        target = e.worlds.control.joint_target_qd.numpy().reshape(2, -1)
        frame = e.frame.cpu().numpy()
        assert (frame == 3).all()
        expect = rates[reference.clip_start[0] + frame, lay.hinge_dof_start:] if on else 0.0
        np.testing.assert_array_equal(target[:, lay.hinge_dof_start:], np.broadcast_to(expect, target[:, lay.hinge_dof_start:].shape))
        if on:
            assert np.abs(expect).max() > 0.5, "the running clip's hinges move"
        assert not target[:, :lay.hinge_dof_start].any(), "the free root is not driven"


@pytest.mark.skipif(not wp.is_cuda_available(), reason="needs CUDA")
def test_a_step_launched_kernel_by_kernel_advances_the_state_as_its_graph_does():
    """``step(capture=False)`` (for profilers) and the captured graph run the same kernels on the same buffers:
    mixing them, two envs of one seed stay together."""
    from morph_warp.assets import asset_path
    from morph_warp.motion.formats import read_motions

    reference = build_reference(read_motions(asset_path("samples/run_in_circle_results.npy")), 30.0)
    envs = [ImitationEnv(reference, EnvConfig(world_count=4, seed=1), device="cuda") for _ in range(2)]
    actions = torch.zeros((4, envs[0].action_size), device="cuda")
    for e in envs:
        e.reset()
    for k in range(6):
        envs[0].step(actions)  # always the graph
        envs[1].step(actions, capture=k % 2 == 0)  # the graph, then launched one by one, in turn
    torch.cuda.synchronize()
    torch.testing.assert_close(envs[1].obs, envs[0].obs, rtol=1e-4, atol=1e-4)
    assert torch.equal(envs[1].episode_length, envs[0].episode_length)


def test_lookahead_columns_follow_the_imitation_ones_and_equal_the_numpy_twin(env):
    from morph_warp.kernels import imitation, lookahead

    e = ImitationEnv(env.reference, EnvConfig(world_count=4, seed=1, first_frame_share=0.0, lookahead_steps=(5, 15)),
                     device="cpu")
    e.reset()
    for _ in range(3):
        e.step(torch.zeros(4, 69))
    d = imitation.observation_size(24)
    assert e.observation_size == d + lookahead.lookahead_size(24, 2) == d + 144
    want = lookahead.lookahead_numpy(e.state.body_q.numpy(), e.ref[0].numpy(), e._frame.numpy(), e._clip_last.numpy(), [5, 15], 24)
    np.testing.assert_allclose(e.obs[:, d:].numpy(), want, atol=2e-5)
    # the imitation columns are those of an env without lookahead in the same state
    plain = imitation.observation_numpy(e.state.body_q.numpy(), e.state.body_qd.numpy(), e.worlds.model.body_com.numpy(),
                                        tuple(a.numpy() for a in e.ref), e._frame.numpy(), e._clip_last.numpy(), 24)
    np.testing.assert_allclose(e.obs[:, :d].numpy(), plain, atol=2e-4)
    with pytest.raises(ValueError, match="lookahead_steps"):
        ImitationEnv(env.reference, EnvConfig(world_count=2, lookahead_steps=(0, 5)), device="cpu")


@pytest.mark.skipif(not wp.is_cuda_available(), reason="needs CUDA")
def test_on_cuda_the_lookahead_columns_of_the_captured_step_equal_the_numpy_twin():
    """The lookahead kernel inside the step's CUDA graph (``kernels/lookahead.py``) reads the frames the step reached."""
    from morph_warp.assets import asset_path
    from morph_warp.kernels import imitation, lookahead
    from morph_warp.motion.formats import read_motions

    reference = build_reference(read_motions(asset_path("samples/run_in_circle_results.npy")), 30.0)
    e = ImitationEnv(reference, EnvConfig(world_count=16, seed=1, lookahead_steps=(2, 15, 90)), device="cuda")
    e.reset()
    for _ in range(20):
        e.step(torch.zeros((16, e.action_size), device="cuda"))
    wp.synchronize()
    d = imitation.observation_size(24)
    want = lookahead.lookahead_numpy(e.state.body_q.numpy(), e.ref[0].numpy(), e._frame.numpy(), e._clip_last.numpy(),
                                     [2, 15, 90], 24)
    np.testing.assert_allclose(e.obs[:, d:].cpu().numpy(), want, atol=1e-4)
