"""Batched imitation environment: N Newton worlds of the SMPL humanoid imitating reference clips.

One policy step (all on the device, no host synchronisation; on CUDA captured once as a graph):
  actions -> PD targets -> physics substeps (SolverMuJoCo) -> frame + 1 -> reward terms, MPJPE,
  termination (MPJPE > max_mpjpe_m or non-finite state) and truncation (end of clip) -> weighted
  reward -> hard-negative weights -> resets of done worlds (reference state initialisation at a
  sampled clip and frame) -> observations.
Observations, rewards and dones are Warp arrays; ``obs``, ``reward``, ``done``... are torch views
of the same memory (``wp.to_torch``), so the learner reads them zero-copy.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field

import numpy as np
import warp as wp

import newton
from morph_warp.kernels import contact_slip, env_ops, imitation, lookahead, sampling
from morph_warp.kernels.shape_height import warp_shapes
from morph_warp.motion.body_shapes import smpl_body_shapes
from morph_warp.sim.humanoid import build_humanoid_worlds
from morph_warp.sim.reference import ReferenceClips, ground_offsets, shifted_vertically


@dataclass
class EnvConfig:
    """Settings of the imitation environment (defaults: the paper's and PHC's)."""

    world_count: int = 16
    """number of parallel worlds N"""
    physics_hz: float = 60.0
    """physics frame rate (Hz)"""
    substeps: int = 2
    """solver substeps per physics frame (60 Hz x 2 = 120 Hz solver steps)"""
    control_hz: float = 30.0
    """policy rate (Hz); the reference clips are resampled to it"""
    action_mode: str = "residual"
    """'residual': target = reference angle + action_scale * a; 'absolute' (the paper's): a in [-1, 1] spans the joint range"""
    action_scale: float = 0.5
    """radians per unit action in residual mode"""
    max_mpjpe_m: float = 0.5
    """early termination when the mean body position error exceeds this (metres)"""
    max_body_error_m: float | None = None
    """early termination also when any one body is farther than this from its reference (metres; none: off). At the
    mean's 0.5 m a half-fallen humanoid runs on; a bound on the worst body ends such episodes sooner (PHC trains with
    0.25 m on the worst body; untested on a GPU, no gain on one walk on CPU). Training episodes only: refine and
    training's evaluation judge failure by ``max_mpjpe_m`` alone"""
    max_root_drift_m: float | None = None
    """when set, training episodes judge the mean error about the root instead (metres): an episode ends when the pose
    error (mean over bodies of each body's offset from the pelvis against the reference's) exceeds ``max_mpjpe_m`` or
    the pelvis is farther than this from the reference's; none: the paper's rule, the mean body position error. For
    references that float and glide (generated dance clips move their pelvis at 1 m/s with the feet off the floor), so
    that a humanoid that must walk to travel is not ended for falling behind while its pose still follows. Untested on
    a GPU. Training episodes only, like ``max_body_error_m``: refine and training's evaluation keep the paper's rule"""
    max_body_speed: float = 50.0
    """a world with a body centre of mass faster than this (m/s) has exploded: it is terminated like a non-finite state.
    Such worlds (finite but absurd velocities) otherwise stay alive while their positions are near the reference and
    put values of 1e4 and more into the observations, which ruin the running observation normaliser"""
    max_body_angvel: float = 200.0
    """the same for a body's angular speed (rad/s); fast human limbs spin at tens of rad/s"""
    k_rot: float = 10.0
    """sharpness of the rotation term exp(-k mean angle^2), 1/rad^2"""
    k_pos: float = 100.0
    """sharpness of the position term exp(-k mean squared error), 1/m^2"""
    k_vel: float = 0.1
    """sharpness of the linear velocity term, s^2/m^2"""
    k_angvel: float = 0.1
    """sharpness of the angular velocity term, s^2/rad^2"""
    w_rot: float = 0.3
    """weight of the rotation term"""
    w_pos: float = 0.5
    """weight of the position term"""
    w_vel: float = 0.1
    """weight of the linear velocity term"""
    w_angvel: float = 0.1
    """weight of the angular velocity term"""
    w_energy: float = 0.0005
    """weight of the energy term (-sum |tau * qdot|, watts)"""
    w_slip: float = 0.0
    """weight of the contact-slip term exp(-k_slip * mean horizontal speed of the foot points touching the floor)
    (``kernels/contact_slip.py``). Trained policies slide their standing feet at 0.15 m/s (median, walks), where zero
    actions slide 0.01 m/s and a foot box on the same floor holds (benchmarks/RESULTS.md "The trained feet slide");
    the imitation terms hardly see it. On one walk (CPU, one seed each) 0.2 left that slip as it was and 0.5 cut it by
    14% ("A contact-slip reward term"). 0: computed and shown, not rewarded (every policy trained before 2026-12-21)"""
    k_slip: float = 5.0
    """sharpness of the contact-slip term, s/m: a 0.15 m/s slide scores exp(-0.75) = 0.47, 0.02 m/s scores 0.9"""
    slip_gate: str = "contact"
    """which foot shapes the slip term counts: 'contact', those the simulated humanoid touches the floor with (every
    policy trained before 2026-12-21), or 'reference', those the reference stands on at the current frame (lowest
    point within ``slip_stance_height_m`` of the floor), wherever the simulated foot is. Under 'contact' a lifted foot
    never slips, so the term also pays for feet kept off the floor (trained walks seldom stand flat); 'reference'
    asks for still feet where the reference plants them. On one walk (CPU, one seed, ``w_slip`` 0.5) it cut the
    standing feet's slip by 12%, as the contact gate did, and fewer feet stood flat (benchmarks/RESULTS.md "The slip
    term gated on the reference's stance"). Untested on a GPU"""
    slip_stance_height_m: float = 0.02
    """the 'reference' gate's stance height (metres above the floor, of the grounded reference's foot shapes)"""
    energy_clip_w: float = 200.0
    """the energy term counts at most this much power (W) per step, so it costs at most w_energy * 200 = 0.1, a tenth
    of a perfect imitation step. Unclipped, falling worlds reached 1e6 W (weighted -500) in an H100 run; clipped at
    2000 W, open-loop PD on the shared clips still drew 230-920 W (median), which made the mean step reward negative
    on 7 of 14 clips (CPU, 60 steps): ending an episode early then pays, and the policy learnt to fall"""
    energy_grace_steps: int = 3
    """policy steps after a reset during which the energy term is not counted (as PHC): reference state starts
    come with velocities the PD drives do not match yet"""
    gains: str = "phc"
    """PD gain table: 'phc' or 'morph' (Morph's code). PHC's stiffer ankles hold an open-loop standing
    reference better: MPJPE after 0.83 s of zero residual actions 27 mm vs 51 mm (CPU, tests/test_env.py)"""
    velocity_feedforward: bool = False
    """the PD drives also aim at the reference's hinge rates of the next frame (clipped like reset states, to
    +-``reset_max_hinge_rate``): torque kp (q_target - q) + kd (qd_ref - qd), not kp (q_target - q) - kd qd. With zero
    velocity targets a drive lags a moving target by about kd / kp = 0.1 s (3 policy frames) for every gain of both
    tables, which the policy must otherwise learn to lead. The torques still come from the joint drives alone (no
    root forces). False: the paper's and PHC's drives (and every policy trained before 2026-12-21)"""
    hard_negative: bool = True
    """draw clips in proportion to their smoothed failure rate (``kernels/sampling.py``; the trainer updates the
    weights once per iteration with :meth:`ImitationEnv.update_hard_negative_weights`)"""
    ground_resets: bool = True
    """a reference state start below the floor is raised until the lowest point of the humanoid's collision shapes is
    at z = 0 (starts above the floor are left as they are: they fall). Generated clips sink: 36% of the shared clips'
    frames are more than 1 cm under the floor, some 48 cm, and a start inside the floor is thrown out by the contacts"""
    reset_max_hinge_rate: float = 30.0
    """reference hinge rates are clipped to +-this (rad/s) in reset states: Euler-angle rates spike where a pose passes
    near a singularity or between angle branches (10% of the shared clips' frames have a hinge above 20 rad/s, up to
    88 rad/s, while their bodies turn at most 47 rad/s); fast human joints reach 20-30 rad/s"""
    observation_version: int = imitation.OBSERVATION_VERSION
    """observation layout (``kernels/imitation.py``, ``OBSERVATION_VERSIONS``): 2, or 1 for policies trained before
    2026-12-17 (their d_angvel block read the reference one frame early)"""
    ground_reference: bool = True
    """put the reference on the floor frame by frame before imitating it (``sim.reference.ground_offsets``): frames
    below the floor are raised by their depth, and frames in the air for a whole ``float_window_s`` are lowered. Only
    the targets move; refine still compares its output with the input as given. Generated clips sink and float: of
    the shared clips' frames 36% are more than 1 cm under the floor (down to 47 cm) and 30% float more than 5 cm
    (up to 62 cm), targets no physical humanoid can follow. Raising them did not change random-start survival, with
    zero actions or with the first bundled policy (2026-12-14; CPU, benchmarks/RESULTS.md); a perfect imitation now
    scores a perfect reward. The bundled policy of 2026-12-21 trained with it. False imitates the reference as it is
    (policies trained before 2026-12-17 did)"""
    float_window_s: float = 1.0
    """seconds a frame's whole neighbourhood must be off the floor before ``ground_reference`` lowers it (a jump's
    flight is shorter); 0 never lowers"""
    random_start: bool = True
    """reference state initialisation at a random frame (False: every episode starts at frame 0)"""
    first_frame_share: float = 0.25
    """with ``random_start``, the share of episodes that start at their clip's first frame instead of a uniformly drawn
    one (``kernels/sampling.py``). Refine, and training's evaluation, simulate every clip from its first frame, while
    uniform starts begin in a clip's first second in only 1 of (clip length in seconds) episodes: trained on one
    10-second walk (CPU, benchmarks/RESULTS.md), the policy got through 17-37% of it from frame 0 for 290 iterations
    before it held the whole walk. On that walk a share of 0.25 did not help: it never held the walk in 399 iterations
    (one seed; benchmarks/RESULTS.md "More epochs per update"). From scratch on 270 clips on a GPU (16,384 worlds) it
    and 16-step rollouts together imitated 90.4% of them from frame 0 after 24 minutes, 6 of the 15 runs among them,
    against 84.1% and no run with share 0 and 32 steps (one seed each; which of the two helped is not measured), so
    0.25 is the default since 2026-12-24.
    0: uniform starts only (every policy trained before 2026-12-21, the bundled one too)"""
    auto_reset: bool = True
    """reset done worlds inside ``step`` (training); False leaves them running (evaluation, refinement)"""
    seed: int = 0
    """seed of the clip and start-frame draws"""
    solver_options: dict = field(default_factory=dict)
    """extra keyword arguments for newton.solvers.SolverMuJoCo (over sim.humanoid.DEFAULT_SOLVER_OPTIONS)"""
    floor_height_m: float = 0.0025
    """height of the simulated ground plane (metres). MuJoCo's contacts are soft: a body resting on the plane sinks
    into it until the constraint force carries the weight. The plane is raised by that depth, so that resting bodies
    touch z = 0, where the motions and the metrics have the floor (a contact offset, as PhysX's rest offset;
    SolverMuJoCo zeroes geom margins on the box feet, so MuJoCo's margin cannot do it). The depth is calibrated on
    refined motion: with the first bundled policy (2026-12-14) on 200 held-out clips (CPU), accepted clips' Penetrate
    was 2.5 mm on the plane at 0 and 0.5 mm at 0.0025 (a T-pose flat on both feet sinks only 0.7 mm, so it stands
    1.8 mm above z = 0, within the metrics' 5 mm contact eps). 0 is the old floor. With the stiffer contacts since
    (0.0125 and 0.0083 s) Penetrate is mostly the impacts': refining with the plane at 4 or 5.5 mm lowers it by a fifth
    to a half, but raises the walks' MPJPE by 0.4-0.7 mm (benchmarks/RESULTS.md, "The floor plane raised"), so
    2.5 mm stays the default. Trained on the plane at 4 mm instead (18 minutes, 0.0083 s), a policy got the walks
    back (39.3 mm) at Penetrate 0.12-0.65 mm: the bundled policy since 2026-12-25 (its saved config has 0.004)"""
    contact_timeconst_s: float = 0.02
    """time constant of the contacts with the floor, seconds (MuJoCo solref (t, 1): every humanoid shape and the plane
    get stiffness 1 / t^2 and damping 2 / t); smaller is stiffer. 0.02 is Newton's default (ke 2500, kd 100).
    MuJoCo raises t to 2 solver steps (1/60 s at the default 60 Hz x 2), so a stiffer contact needs more --env.substeps.
    Measured with a policy trained at 0.02 on 200 held-out procedural clips (CPU, 2026-12-22, benchmarks/contact_probe.py):
    Penetrate 4.0 mm at 0.02, 3.0 at 1/60, 1.3 at 0.0125 with --env.substeps 3, 0.35 at 1/120 with --env.substeps 4,
    but 178, 176, 165 and 110 of the 200 clips accepted (the 14 shared clips: 8, 8, 2, 0): a policy does not carry
    over to other contacts, so choose it before training. Trained further at 0.0125 with --env.substeps 3 (18 minutes,
    H100), it accepted 180 of the 200 at 1.4 mm (the bundled policy until 2026-12-24); continued at 1/120 s with
    --env.substeps 4 (20 minutes, then 18 on the plane at 4 mm), 181 at 0.28 mm: the bundled one since 2026-12-25,
    whose saved config refine uses (see benchmarks/RESULTS.md)"""

    contact_solimp: tuple[float, ...] = ()
    """MuJoCo's impedance of the contacts with the floor, (dmin, dmax, width[, midpoint, power]) on every humanoid shape
    and the plane (``sim.humanoid.solimp_vector``); empty: MuJoCo's (0.9, 0.95, 0.001, 0.5, 2), which every policy
    trained so far had. The bundled policy's Penetrate on the accepted shared clips is single frames 10-17 mm deep, two
    thirds of it at the toe boxes; a harder impedance does not help: refined with (0.95, 0.99, 0.001) and (0.99, 0.999,
    0.001) it rose (shared 0.65 -> 0.74 and 0.73 mm, walks 0.12 -> 0.14), the walks' MPJPE by 0.7-1.1 mm, and a
    humanoid held standing at 120 Hz rocked and sank up to 12 mm instead of 0.7 (benchmarks/RESULTS.md, "A harder
    contact impedance")"""
    lookahead_steps: tuple[int, ...] = ()
    """policy frames after the current one whose reference body positions the observation also shows, about the
    simulated root in its heading frame (``kernels/lookahead.py``; each >= 2, since the imitation columns already show
    the next frame), e.g. (5, 15): 1/6 and 1/2 s ahead at 30 Hz. The clean walks lose their error, and the shared
    clips that fail fall, in their first second, where the reference starts to move abruptly (benchmarks/RESULTS.md).
    Empty: no lookahead (every policy trained before 2026-12-25). ``--init`` from a policy without it widens that
    policy's first layer with zero weights for the new columns, so the run starts from the same actions"""
    toe_gain_scale: float = 1.0
    """factor on both PD gains of the two toe joints (SMPL's left/right_foot; the PHC table's 500/50, Morph's 200/20).
    The toe boxes are light (about 0.25 kg) and their drives stiff, so a reference toe that points below the sole
    presses the simulated toe into the floor: most of the bundled policy's Penetrate on the accepted shared clips is
    single frames 10-17 mm deep at the toe boxes. Softer toes do not take it out: the bundled policy refined with 0.4
    and 0.2 gave shared Penetrate 0.66 and 0.53 mm (0.65 at 1), the latter with 2 shared clips fewer accepted
    (benchmarks/RESULTS.md, "Softer toe drives"). 1: the table's gains, which every policy trained with"""
    dense_mass_factor: bool = True
    """factorise the humanoid's mass matrix (one kinematic tree of 75 DoFs) with one dense tile Cholesky a world
    (``sim.humanoid.DENSE_FACTOR_BLOCK_DIM`` threads) instead of MuJoCo Warp's sparse LDL, which it uses for trees over
    64 DoFs (``sim.humanoid.dense_mass_factorization``). The same physics up to float rounding (which, as the GPU's
    own, moves borderline clips: on the 14 shared clips the bundled policy accepts 7 with it and 6 without, on CPU,
    ``benchmarks/mass_factor.py``), so checkpoints saved before the field existed take it too. Measured: refine's
    simulation 1.12x faster on CPU; on an H100 at 16,384 worlds an env step 1.28x and a training iteration 1.19x
    faster (benchmarks/RESULTS.md). False for side-by-side benchmarks"""

    @property
    def solver_steps_per_control(self) -> int:
        ratio = self.physics_hz / self.control_hz
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise ValueError("physics_hz must be a whole multiple of control_hz")
        return int(round(ratio)) * self.substeps

    @property
    def term_weights(self) -> np.ndarray:
        return np.array([self.w_rot, self.w_pos, self.w_vel, self.w_angvel, self.w_energy, self.w_slip], np.float32)


SAVED_CONFIG_DEFAULTS = {"observation_version": 1, "ground_reference": False, "velocity_feedforward": False,
                         "contact_timeconst_s": 0.02, "first_frame_share": 0.0}
"""values for the ``EnvConfig`` fields a saved config (a checkpoint's) lacks because it was written before they
existed: what the env of the run that saved it did. Fresh configs take the field defaults."""


def build_env_worlds(config: EnvConfig, device=None):
    """The ``sim.humanoid.HumanoidWorlds`` an :class:`ImitationEnv` of ``config`` simulates in (``config.world_count``
    worlds with its gains, solver options, floor, drives and contact). They depend on no clip, so they can be built
    before the reference is known."""
    return build_humanoid_worlds(config.world_count, device=device, gains=config.gains, solver_options=config.solver_options,
                                 floor_height_m=config.floor_height_m, velocity_targets=config.velocity_feedforward,
                                 contact_timeconst_s=config.contact_timeconst_s, dense_mass_factor=config.dense_mass_factor,
                                 contact_solimp=config.contact_solimp, toe_gain_scale=config.toe_gain_scale)


def saved_env_values(values: dict | None) -> dict:
    """A checkpoint's saved env config ``values`` completed with :data:`SAVED_CONFIG_DEFAULTS`."""
    return {**SAVED_CONFIG_DEFAULTS, **dict(values or {})}


def clamped_joint_q(joint_q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """(F, 76) float32 reference joint coordinates with the hinge angles clipped into their limits (radians).

    The reset state and the PD targets' base come from these. Generated poses break the limits (a knee
    bent sideways, an arm through the body: on the shared clips 54% of frames have a hinge more than
    0.5 rad outside on either Euler branch); started there, the limit constraints fling the limbs.
    """
    q = np.array(joint_q, dtype=np.float32, copy=True)
    q[:, 7:] = np.clip(q[:, 7:], np.asarray(lower, np.float32), np.asarray(upper, np.float32))
    return q


def lowest_heights(reference: ReferenceClips, frames=None, device=None, block: int = 65536,
                   joint_q: np.ndarray | None = None) -> np.ndarray:
    """(len(frames),) float32 height (m; negative: below the floor z = 0) of the lowest point of the humanoid's
    collision shapes posed at each of ``frames`` (default: every frame) of ``reference``; Warp kernel on
    ``device`` (``kernels/shape_height.py``), in blocks of ``block`` frames.

    With ``joint_q`` (F, 76) the pose of a frame f whose ``joint_q[f]`` differs from the reference's own coordinates
    is the humanoid's forward kinematics of ``joint_q[f]`` (e.g. the reset state, whose hinges are clipped into their
    limits); the other frames keep the reference's bodies, which are that same pose."""
    return _shape_heights(reference, frames, device, block, joint_q)[0]


def foot_heights(reference: ReferenceClips, device=None, block: int = 65536) -> np.ndarray:
    """(F, 4) float32 height (m above the floor z = 0) of the lowest point of each foot shape (``BodyShapes.foot``
    order: left foot, left toe, right foot, right toe) in every frame of ``reference``; as :func:`lowest_heights`."""
    return _shape_heights(reference, None, device, block, None)[1]


def _shape_heights(reference, frames, device, block, joint_q):
    from morph_warp.kernels.shape_height import shape_height

    shapes = smpl_body_shapes()
    frames = np.arange(reference.frame_count) if frames is None else np.asarray(frames)
    lowest = np.empty(len(frames), np.float32)
    feet = np.empty((len(frames), len(shapes.foot)), np.float32)
    for i in range(0, len(frames), block):
        f = frames[i:i + block]
        lowest[i:i + block], points = shape_height(shapes, _frame_poses(reference, f, joint_q), device=device)
        feet[i:i + block] = points[..., 2]
    return lowest, feet


def _frame_poses(reference: ReferenceClips, frames: np.ndarray, joint_q: np.ndarray | None) -> np.ndarray:
    """(len(frames), 24, 7) body transforms (position, quaternion xyzw; world, metres) of ``frames``, posed by
    ``joint_q`` where it differs from the reference's coordinates (forward kinematics only for those frames)."""
    poses = np.concatenate([reference.body_pos[frames], reference.body_rot[frames]], -1)
    if joint_q is None:
        return poses
    q = np.asarray(joint_q)[frames]
    moved = np.any(q != reference.joint_q[frames], axis=1)
    if moved.any():
        from morph_warp.motion.joint_coords import joint_q_to_local_rotations
        from morph_warp.motion.kinematics import forward_kinematics

        rotations, root = joint_q_to_local_rotations(q[moved])
        g, p = forward_kinematics(rotations, root)
        poses[moved] = np.concatenate([p, g], -1)
    return poses


def start_lifts(reference: ReferenceClips, every_frame: bool = True, device=None, block: int = 65536,
                joint_q: np.ndarray | None = None) -> np.ndarray:
    """(F,) float32 metres (>= 0) to raise the root of a reference state start at each frame so that the lowest
    point of the humanoid's collision shapes is not below the floor.

    ``joint_q`` (F, 76): the coordinates the worlds are reset to (the env's: hinges clipped into their limits), when
    they differ from the reference's pose. Clipping moves the limbs, and the lift must fit the pose the world gets:
    on the grounded shared clips, lifts of the unclipped pose left 10.7% of the reset poses more than 5 mm under the
    floor (4.7% more than 2 cm, the worst 24 cm), where the contacts threw them out at the first step.
    Only the frames an episode can start at are computed: every frame, or (``every_frame`` False) the
    first frame of each clip; the others are 0. Warp kernel on ``device``, in blocks of ``block`` frames.
    """
    frames = np.arange(reference.frame_count) if every_frame else np.asarray(reference.clip_start)
    lift = np.zeros(reference.frame_count, np.float32)
    lift[frames] = np.maximum(0.0, -lowest_heights(reference, frames, device, block, joint_q=joint_q))
    return lift


class ImitationEnv:
    """N humanoid worlds imitating ``reference`` (see the module docstring).

    Attributes (torch views of device memory, N = world_count, H = 69 hinges):
        obs (N, D) float32 observation (layout: ``morph_warp.kernels.imitation``);
        actions (N, H) float32, written by the caller before ``step``;
        reward (N,) weighted sum of the terms; terms (N, 6) unweighted (rot, pos, vel, angvel, energy, slip);
        mpjpe (N,) metres; terminated, truncated, done (N,) int32 of the last step;
        episode_return (N,), episode_length (N,) int32 of each world's current episode (for a world
            done in the last step: of the episode that just ended);
        world_clip (N,) int32 clip index of each world; weights (C,) hard-negative weights.

    ``clip_scale`` (optional, (C,) positive finite): fixed per-clip factors of the draw (training's
    ``--motion-weights``): a resetting world draws a clip in proportion to its hard-negative weight times its factor.
    """

    term_names = imitation.REWARD_TERMS + (contact_slip.TERM,)

    def __init__(self, reference: ReferenceClips, config: EnvConfig | None = None, device=None, clip_scale=None,
                 humanoid_worlds=None):
        """``humanoid_worlds``: optional :func:`build_env_worlds` of ``config`` on ``device``, built beforehand (e.g.
        while refine's worker processes prepare the clips) and not yet stepped; None builds them here."""
        self.config = cfg = config or EnvConfig()
        if abs(reference.fps - cfg.control_hz) > 1e-6:
            raise ValueError(f"reference is at {reference.fps} fps, the policy runs at {cfg.control_hz} Hz")
        if clip_scale is not None:
            clip_scale = np.asarray(clip_scale, dtype=np.float32)
            if clip_scale.shape != (reference.clip_count,) or not (np.isfinite(clip_scale).all() and (clip_scale > 0).all()):
                raise ValueError(f"clip_scale must be ({reference.clip_count},) positive finite factors")
        self.device = wp.get_device(device)
        if cfg.ground_reference:
            offsets = ground_offsets(reference, lowest_heights(reference, device=self.device), cfg.float_window_s)
            reference = shifted_vertically(reference, offsets)
        self.reference = reference
        if humanoid_worlds is not None and humanoid_worlds.world_count != cfg.world_count:
            raise ValueError(f"humanoid_worlds has {humanoid_worlds.world_count} worlds; the config {cfg.world_count}")
        self.worlds = humanoid_worlds if humanoid_worlds is not None else build_env_worlds(cfg, self.device)
        # MuJoCo Warp prints a line per world and substep on a constraint/contact capacity overflow (thousands a
        # second in training); the env counts overflowed world-steps instead (take_overflow_steps)
        self.worlds.solver.mjw_model.opt.warn_overflow = 0
        lay = self.worlds.layout
        self.layout = lay
        n, b, c = cfg.world_count, lay.body_count, reference.clip_count
        self.world_count, self.body_count = n, b
        self.hinge_count = lay.joint_coord_count - lay.hinge_coord_start
        self.sim_dt = 1.0 / (cfg.physics_hz * cfg.substeps)
        self._steps = cfg.solver_steps_per_control
        d = self.device

        def arr(x, dtype):
            return wp.array(np.ascontiguousarray(x), dtype=dtype, device=d)

        self.ref = (
            arr(reference.body_pos.reshape(-1, 3), wp.vec3),
            arr(reference.body_rot.reshape(-1, 4), wp.quat),
            arr(reference.body_vel.reshape(-1, 3), wp.vec3),
            arr(reference.body_angvel.reshape(-1, 3), wp.vec3),
        )
        reset_q = clamped_joint_q(reference.joint_q, lay.hinge_lower, lay.hinge_upper)
        self.ref_q = arr(reset_q.reshape(-1), wp.float32)
        ref_qd = np.array(reference.joint_qd, dtype=np.float32, copy=True)
        ref_qd[:, lay.hinge_dof_start:] = np.clip(ref_qd[:, lay.hinge_dof_start:], -cfg.reset_max_hinge_rate, cfg.reset_max_hinge_rate)
        self.ref_qd = arr(ref_qd.reshape(-1), wp.float32)
        self.ref_lift = arr(start_lifts(reference, cfg.random_start, d, joint_q=reset_q) if cfg.ground_resets
                            else np.zeros(reference.frame_count, np.float32), wp.float32)
        self.clip_start = arr(reference.clip_start, wp.int32)
        self.clip_length = arr(reference.clip_length, wp.int32)
        self._weights = wp.ones(c, dtype=wp.float32, device=d)
        self._cdf = wp.zeros(c, dtype=wp.float32, device=d)
        self._clip_scale = None if clip_scale is None else arr(clip_scale, wp.float32)
        self._scaled = None if clip_scale is None else wp.zeros(c, dtype=wp.float32, device=d)
        self._clip_ended = wp.zeros(c, dtype=wp.int32, device=d)
        self._clip_failed = wp.zeros(c, dtype=wp.int32, device=d)
        self._lower = arr(lay.hinge_lower, wp.float32)
        self._upper = arr(lay.hinge_upper, wp.float32)
        self._term_weights = arr(cfg.term_weights, wp.float32)
        # the shape table the bundled humanoid was generated from, as lowest_heights reads it (no second MJCF parse)
        self._shapes = warp_shapes(smpl_body_shapes(), device=d)
        self._slip_gate = contact_slip.GATES[cfg.slip_gate]
        stance = np.zeros((1, self._shapes.foot.shape[0]), np.int32)  # the contact gate reads no table
        if self._slip_gate == contact_slip.GATE_REFERENCE:
            stance = contact_slip.reference_foot_stance(foot_heights(reference, d), cfg.slip_stance_height_m)
        self._stance = arr(stance, wp.int32)
        self._seed = arr(np.array([cfg.seed * 7919 + 1], np.int32), wp.int32)
        model = self.worlds.model
        self._root_com = arr(model.body_com.numpy().reshape(n, b, 3)[:, 0], wp.vec3)

        self._actions = wp.zeros((n, self.hinge_count), dtype=wp.float32, device=d)
        if any(int(k) < 1 for k in cfg.lookahead_steps):  # a frame behind the current one would read another clip's
            raise ValueError(f"lookahead_steps must be >= 1 frame ahead, got {tuple(cfg.lookahead_steps)}")
        self._lookahead = arr(np.asarray(cfg.lookahead_steps, np.int32), wp.int32) if cfg.lookahead_steps else None
        width = imitation.observation_size(b) + lookahead.lookahead_size(b, len(cfg.lookahead_steps))
        self._obs = wp.zeros((n, width), dtype=wp.float32, device=d)
        self._terms = wp.zeros((n, len(self.term_names)), dtype=wp.float32, device=d)
        self._reward = wp.zeros(n, dtype=wp.float32, device=d)
        self._mpjpe = wp.zeros(n, dtype=wp.float32, device=d)
        self._terminated = wp.zeros(n, dtype=wp.int32, device=d)
        self._truncated = wp.zeros(n, dtype=wp.int32, device=d)
        self._done = wp.zeros(n, dtype=wp.int32, device=d)
        self._overflow_steps = wp.zeros(n, dtype=wp.int32, device=d)
        self._overflow_bits = wp.zeros(n, dtype=wp.int32, device=d)  # of the solver steps of the current policy step
        self._episode_return = wp.zeros(n, dtype=wp.float32, device=d)
        self._episode_length = wp.zeros(n, dtype=wp.int32, device=d)
        self._world_clip = wp.zeros(n, dtype=wp.int32, device=d)
        self._frame = wp.zeros(n, dtype=wp.int32, device=d)
        self._clip_last = wp.zeros(n, dtype=wp.int32, device=d)
        self._world_mask = wp.zeros(n + 1, dtype=wp.bool, device=d)
        self._articulation_mask = wp.zeros(n, dtype=wp.bool, device=d)
        self._graph = None
        self._bind_torch()
        # Warp runs on its own stream (graph capture is impossible on torch's legacy default stream);
        # stream waits order it with the learner's torch work on the shared tensors, without host sync.
        self._torch_stream = self._warp_stream = None
        if self.device.is_cuda:
            import torch

            self._torch_stream = wp.stream_from_torch(torch.cuda.current_stream(self.obs.device))
            self._warp_stream = wp.get_stream(self.device)

    @contextlib.contextmanager
    def _on_stream(self):
        """Device work after torch's pending writes (actions, weights), and torch's reads after it."""
        if self._warp_stream is None:
            yield
            return
        self._warp_stream.wait_stream(self._torch_stream)
        with wp.ScopedStream(self._warp_stream):
            yield
        self._torch_stream.wait_stream(self._warp_stream)

    # ------------------------------------------------------------------ torch views
    def _bind_torch(self):
        t = wp.to_torch
        self.obs, self.actions, self.reward, self.terms = t(self._obs), t(self._actions), t(self._reward), t(self._terms)
        self.mpjpe, self.terminated, self.truncated, self.done = t(self._mpjpe), t(self._terminated), t(self._truncated), t(self._done)
        self.episode_return, self.episode_length = t(self._episode_return), t(self._episode_length)
        self.world_clip, self.frame, self.weights = t(self._world_clip), t(self._frame), t(self._weights)
        self.clip_ended, self.clip_failed = t(self._clip_ended), t(self._clip_failed)
        self.overflow_steps = t(self._overflow_steps)

    @property
    def observation_size(self) -> int:
        return int(self._obs.shape[1])

    @property
    def action_size(self) -> int:
        return self.hinge_count

    @property
    def state(self) -> newton.State:
        """The current Newton state (body_q, body_qd, joint_q, joint_qd of every world)."""
        return self.worlds.state_0

    # ------------------------------------------------------------------ device work
    def _reset_masked(self, need: wp.array, sample: bool = True):
        """Put worlds with need != 0 at their reference state (after sampling a clip and frame), refresh body poses."""
        w, d = self.worlds, self.device
        lay = self.layout
        if sample:
            sampling.sample_clips(need, self._weights, self._cdf, self.clip_start, self.clip_length, self._seed,
                                  self._world_clip, self._frame, self._clip_last, self.config.random_start,
                                  self.config.first_frame_share, scale=self._clip_scale, scaled=self._scaled, device=d)
        wp.launch(env_ops.reset_worlds_kernel, dim=self.world_count,
                  inputs=[need, self._frame, self.ref_q, self.ref_qd, self.ref_lift, self._root_com, lay.joint_coord_count, lay.joint_dof_count],
                  outputs=[w.state_0.joint_q, w.state_0.joint_qd, w.control.joint_target_q, self._world_mask,
                           self._articulation_mask], device=d)
        w.solver.reset(w.state_0, world_mask=self._world_mask, flags=0)
        newton.eval_fk(w.model, w.state_0.joint_q, w.state_0.joint_qd, w.state_0, mask=self._articulation_mask)
        wp.launch(env_ops.bump_seed_kernel, dim=1, outputs=[self._seed], device=d)

    def _observe(self):
        s = self.worlds.state_0
        imitation.launch_observation(s.body_q, s.body_qd, self.worlds.model.body_com, self.ref, self._frame,
                                     self._clip_last, self.body_count, self._obs, device=self.device,
                                     version=self.config.observation_version)
        if self._lookahead is not None:
            lookahead.launch_lookahead(s.body_q, self.ref[0], self._frame, self._clip_last, self._lookahead, self.body_count,
                                       imitation.observation_size(self.body_count), self._obs, device=self.device)

    def _physics(self):
        w = self.worlds
        for _ in range(self._steps):
            w.state_0.clear_forces()
            w.solver.step(w.state_0, w.state_1, w.control, None, self.sim_dt)
            wp.launch(env_ops.gather_overflow_kernel, dim=self.world_count, inputs=[w.solver.mjw_data.overflow],
                      outputs=[self._overflow_bits], device=self.device)
            w.state_0, w.state_1 = w.state_1, w.state_0

    def _step_device(self):
        cfg, w, d, lay = self.config, self.worlds, self.device, self.layout
        n = self.world_count
        wp.launch(env_ops.apply_actions_kernel, dim=(n, self.hinge_count),
                  inputs=[self._actions, self.ref_q, self._frame, self._clip_last, self._lower, self._upper,
                          lay.joint_coord_count, lay.hinge_coord_start,
                          env_ops.ACTION_RESIDUAL if cfg.action_mode == "residual" else env_ops.ACTION_ABSOLUTE,
                          float(cfg.action_scale)],
                  outputs=[w.control.joint_target_q], device=d)
        if cfg.velocity_feedforward:
            wp.launch(env_ops.velocity_targets_kernel, dim=(n, self.hinge_count),
                      inputs=[self.ref_qd, self._frame, self._clip_last, lay.joint_dof_count, lay.hinge_dof_start],
                      outputs=[w.control.joint_target_qd], device=d)
        self._physics()
        wp.launch(env_ops.count_overflow_kernel, dim=n, inputs=[],
                  outputs=[self._overflow_bits, self._overflow_steps], device=d)
        wp.launch(env_ops.advance_frame_kernel, dim=n, inputs=[self._clip_last], outputs=[self._frame], device=d)
        s = w.state_0
        contact_slip.launch_contact_slip(s.body_q, s.body_qd, w.model.body_com, self.body_count, self._shapes, cfg.floor_height_m,
                                         cfg.k_slip, self._terms, self.term_names.index(contact_slip.TERM), device=d,
                                         gate=self._slip_gate, stance=self._stance, frame=self._frame)
        imitation.launch_reward(
            s.body_q, s.body_qd, w.model.body_com, (s.joint_q, s.joint_qd, w.control.joint_target_q, w.control.joint_target_qd), self.ref,
            self._frame, self._clip_last, self.body_count,
            (lay.joint_coord_count, lay.joint_dof_count, lay.hinge_coord_start, lay.hinge_dof_start),
            (w.model.joint_target_ke, w.model.joint_target_kd, cfg.k_rot, cfg.k_pos, cfg.k_vel, cfg.k_angvel),
            cfg.max_mpjpe_m, (self._terms, self._mpjpe, self._terminated, self._truncated), device=d,
            max_speed=cfg.max_body_speed, max_angvel=cfg.max_body_angvel,
            max_body_error=1.0e30 if cfg.max_body_error_m is None else cfg.max_body_error_m,
            max_root_drift=0.0 if cfg.max_root_drift_m is None else cfg.max_root_drift_m)
        wp.launch(env_ops.combine_reward_kernel, dim=n,
                  inputs=[self._terms, self._term_weights, self._terminated, self._truncated,
                          imitation.REWARD_TERMS.index("energy"), float(cfg.energy_clip_w), int(cfg.energy_grace_steps)],
                  outputs=[self._reward, self._done, self._episode_return, self._episode_length], device=d)
        if cfg.hard_negative:
            sampling.count_outcomes(self._done, self._terminated, self._world_clip, self._clip_ended, self._clip_failed, device=d)

    def _post_step_device(self):
        if self.config.auto_reset:
            self._reset_masked(self._done)
        self._observe()

    # ------------------------------------------------------------------ public API
    def reset(self):
        """Reset every world (reference state initialisation); returns ``obs``."""
        with self._on_stream():
            all_worlds = wp.ones(self.world_count, dtype=wp.int32, device=self.device)
            for a in (self._done, self._episode_length, self._episode_return):
                a.zero_()
            self._reset_masked(all_worlds)
            self._observe()
        return self.obs

    def reset_worlds(self, mask):
        """Reset the worlds where ``mask`` (N,) (torch or numpy, bool or int) is set; others are untouched."""
        need = wp.array(np.asarray(mask.cpu() if hasattr(mask, "cpu") else mask).astype(np.int32), dtype=wp.int32, device=self.device)
        with self._on_stream():
            self._reset_masked(need)
            self._observe()
        return self.obs

    def start_clips(self, clips):
        """Start world w on clip ``clips[w]`` at its first frame (reference state); returns ``obs``.

        Args:
            clips: (N,) clip indices (torch or numpy), each in [0, C).
        """
        c = np.asarray(clips.cpu() if hasattr(clips, "cpu") else clips).astype(np.int32)
        if c.shape != (self.world_count,) or c.min() < 0 or c.max() >= self.reference.clip_count:
            raise ValueError(f"clips must be ({self.world_count},) indices below {self.reference.clip_count}")
        with self._on_stream():
            wp.launch(env_ops.assign_clips_kernel, dim=self.world_count,
                      inputs=[wp.array(c, dtype=wp.int32, device=self.device), self.clip_start, self.clip_length],
                      outputs=[self._world_clip, self._frame, self._clip_last], device=self.device)
            for a in (self._done, self._episode_length, self._episode_return):
                a.zero_()
            self._reset_masked(wp.ones(self.world_count, dtype=wp.int32, device=self.device), sample=False)
            self._observe()
        return self.obs

    def take_overflow_steps(self) -> int:
        """World-steps since the last call in which the solver overflowed its per-world constraint or contact
        capacity (``njmax``/``nconmax``; such a step dropped constraints, so its physics is unreliable); resets the count."""
        with self._on_stream():
            count = int(self.overflow_steps.sum())
            self.overflow_steps.zero_()
        return count

    def update_hard_negative_weights(self):
        """Move the clip weights towards the failure rates counted since the last call and clear the counts
        (``kernels/sampling.update_weights``; the trainer calls it once per iteration, after summing
        ``clip_ended`` / ``clip_failed`` over ranks). No-op without ``hard_negative``."""
        if self.config.hard_negative:
            with self._on_stream():
                sampling.update_weights(self._clip_ended, self._clip_failed, self._weights, device=self.device)

    def step(self, actions=None, capture: bool = True):
        """Advance every world one policy step; done worlds are reset before the new ``obs`` is written.

        Args:
            actions: optional (N, 69) torch tensor copied into ``self.actions`` first.
            capture: on CUDA, replay the step's CUDA graph (captured on the first call). False launches the same
                kernels one by one instead, as on CPU: slower, but a profiler then sees each kernel
                (``benchmarks/step_profile.py``). The state advances the same either way.

        Returns:
            (obs, reward, done) torch views; ``terms``, ``mpjpe``, ``terminated``, ``truncated``,
            ``episode_return`` and ``episode_length`` (before the reset) are updated too.
        """
        if actions is not None:
            self.actions.copy_(actions)
        if not self.device.is_cuda:
            self._launch_step()
            return self.obs, self.reward, self.done
        with self._on_stream():
            if not capture:
                self._launch_step()
            else:
                if self._graph is None:
                    if self._steps % 2:
                        raise ValueError("CUDA graph capture needs an even number of solver steps per policy step")
                    with wp.ScopedCapture(device=self.device) as cap:
                        self._launch_step()
                    self._graph = cap.graph
                wp.capture_launch(self._graph)
        return self.obs, self.reward, self.done

    def _launch_step(self):
        """The kernels of one policy step (``step`` replays them as a CUDA graph or launches them as they are)."""
        self._step_device()
        self._post_step_device()
