"""Stage 1 of the Morph method: train the motion imitation policy (Motion Physics Refinement).

Flow of :func:`train`:
  read the motion files -> preprocess each clip (paper's Alg. 1: tilt correction, frame 0 onto the
  floor) -> reference clips at the policy rate -> Motion VAE trained on the reference's consecutive
  pose-feature differences (loaded instead on ``--resume``), then frozen -> ``ImitationEnv`` ->
  ``OnPolicyRunner`` (PPO) with the prior reward ``w_prior * (1 - sigmoid(err))`` added to the env's
  reward -> iterations until ``iterations`` (total) or ``minutes`` (this run) or Ctrl-C.

Outputs in ``out``: ``checkpoint.pt`` (every ``checkpoint_every`` iterations, on Ctrl-C/SIGTERM
and at the end; the one it replaces is kept as ``checkpoint.prev.pt``; see
:mod:`morph_warp.pipeline.checkpoint`), ``history.jsonl`` (one JSON object per iteration, the
runner's statistics plus ``overflow_world_steps`` (solver capacity overflows), ``weight_min``, ``weight_max`` and ``weight_spread`` (max/min) of the
hard-negative weights and ``elapsed_s``, and every ``eval_every`` iterations the ``eval/*`` keys of
:func:`morph_warp.pipeline.evaluate.evaluate_clips` (in one env kept for the run, ``ClipEvaluator``) with ``eval_s``,
its wall seconds; continued on resume), and at the end ``curves.png`` and
``metrics.json`` (with the last evaluation's per-clip results in ``last_eval`` and its iteration in
``last_eval_iteration``; a run of at least ``eval_every`` iterations that was not stopped by Ctrl-C evaluates its
final networks too). With ``rerun`` set, rollouts of the trained policy are recorded to that ``.rrd`` file.

Under ``torchrun`` (WORLD_SIZE > 1) every process runs its own worlds and the ranks train one policy
together (:mod:`morph_warp.pipeline.distributed`); rank 0 alone writes the outputs and prints, the
history holds statistics reduced over the ranks (``env_steps`` counts every rank's steps), and
``metrics.json`` adds ``ranks``, ``worlds_all_ranks`` and ``rank_state_digests`` (one SHA-256 per rank
of its final parameters, normaliser and hard-negative weights: all equal when the ranks agree).
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import json
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from morph_warp.devices import check_device
from morph_warp.errors import InputError
from morph_warp.prior.train import VAEConfig
from morph_warp.rl.config import PPOConfig
from morph_warp.sim.env import EnvConfig, saved_env_values

# TrainConfig fields that describe this invocation, never taken from a resumed checkpoint
RUN_FIELDS = ("motions", "motion_weights", "out", "device", "iterations", "minutes", "resume", "init", "rerun", "format", "fps")
_INIT_AND_RESUME = "starts a new run; --resume continues one: give one of them"
# Worlds of a new run without --worlds, by device kind (EnvConfig's own default, 16, suits tests, not training).
# H100: the env's rate at 4,096 worlds is 84% of that at 8,192 with half the samples per update; 2-core CPU:
# see benchmarks/RESULTS.md, "Training speed on CPU". A resumed run keeps its own count.
DEFAULT_WORLDS = {"cuda": 4096, "cpu": 64}
WORLDS_DEFAULT_TEXT = f"{DEFAULT_WORLDS['cuda']} with --device cuda, {DEFAULT_WORLDS['cpu']} on cpu; a resumed run keeps its own"


def default_world_count(device: str) -> int:
    """Worlds of a new training run on ``device`` when none are given (:data:`DEFAULT_WORLDS`)."""
    return DEFAULT_WORLDS["cuda" if str(device).startswith("cuda") else "cpu"]


@dataclass
class TrainConfig:
    """Stage 1 training settings (the imitation policy and its Motion VAE prior)."""

    motions: tuple[str, ...] = field(metadata={"metavar": "PATH"})
    """motion files or directories (any supported format; directories are searched for .npy, .npz, .bvh)"""
    out: str = field(metadata={"metavar": "DIR"})
    """output directory: checkpoint.pt, checkpoint.prev.pt, history.jsonl, curves.png, metrics.json"""
    motion_weights: tuple[float, ...] = field(default=(), metadata={"metavar": "W"})
    """sampling weight of each --motions path, in order (one positive number per path; every clip of a directory gets
    its weight): a clip is drawn for an episode in proportion to this weight times its hard-negative
    weight. Keeps a small set's share of the draws beside a large one, e.g. --motions SHARED/ PROC/ --motion-weights 8 1.
    Given anew with --motions at every invocation"""
    device: str = "cpu"
    """device of the simulation and the learning: cpu, cuda, cuda:N"""
    iterations: int | None = None
    """stop when the run has done this many PPO iterations in all (iterations before --resume count)"""
    minutes: float | None = None
    """stop after this many minutes of training in this invocation (with --iterations: whichever comes first); the clock
    starts at the first iteration, after the clips, the Motion VAE and the env are set up (logged as "set up in S s")"""
    resume: bool = False
    """continue from OUT/checkpoint.pt: its configs are used, and the config flags given now override them"""
    init: str | None = field(default=None, metadata={"metavar": "POLICY.pt"})
    """start a new run from this policy (a checkpoint.pt, an exported policy, or 'default': the bundled one): its actor
    weights, observation normaliser, env and PPO configs (config flags given now override them); the critic, the
    optimiser and the Motion VAE start fresh, and iterations count from 0; the learning rate starts where the policy's
    run ended (unless --ppo.learning-rate is given). Not with --resume"""
    init_critic_iterations: int = 0
    """with --init: the first this many iterations train only the fresh critic, the actor stays as it is. Measured from
    the first bundled policy (2026-12-14; CPU, 64 worlds): the first actor update's approx-KL was 1.85 at the config's
    starting lr 1e-4, 0.082 at the run's final lr (what --init uses) and 0.085 after 4 critic-only iterations; the
    evaluation MPJPE stayed at 182-186 mm in all three. So it is off by default"""
    rerun: str | None = field(default=None, metadata={"metavar": "FILE.rrd"})
    """at the end, record rollouts of the trained policy (reference and simulated skeletons, contacts, rewards) to this .rrd file"""
    seed: int = 0
    """seeds the clip sampling, the network initialisation, the action noise and the VAE"""
    checkpoint_every: int = 50
    """write OUT/checkpoint.pt every this many iterations (also on Ctrl-C and at the end)"""
    w_prior: float = 0.1
    """weight of the Motion VAE prior reward 1 - sigmoid(err) added to the env reward each step (0 turns the prior off)"""
    format: str | None = None
    """input format, overriding auto-detection: humanml3d, mdm, features263, amass, ours, bvh"""
    fps: float | None = None
    """frame rate of the input, overriding the file's own (HumanML3D/MDM files carry none: 20 is assumed)"""
    max_tilt_deg: float = 10.0
    """preprocessing (paper's Alg. 1): a clip whose first frame leans more than this is rotated upright (degrees)"""
    eval_every: int = 50
    """every this many iterations, simulate every training clip from its first frame with the mean action (as refine
    does) and log eval/completed (share of clips imitated to the end), eval/survived (share of the clips' frames
    simulated before termination) and eval/mpjpe_mm; a run of at least this many
    iterations also evaluates its final networks (metrics.json last_eval); 0: never"""
    tf32: bool = True
    """TensorFloat-32 matrix products in the PPO update and the policy on CUDA (10-bit mantissa inputs, float32
    accumulation; no effect on CPU)"""
    rerun_worlds: int = 2
    """worlds recorded to --rerun"""
    rerun_steps: int = 150
    """policy steps recorded per world to --rerun (150 = 5 s at 30 Hz)"""
    env: EnvConfig = field(default_factory=EnvConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    vae: VAEConfig = field(default_factory=VAEConfig)


def resolve_config(overrides: dict) -> TrainConfig:
    """The TrainConfig of a run from the values given on the command line (a nested dict).

    Without ``resume`` the given values are applied over the defaults (with ``init``, over the policy's
    env and PPO configs), and a run given no world count gets :func:`default_world_count` of its device. With
    ``resume`` they are applied over the configs saved in ``out``'s checkpoint, except the invocation fields
    (:data:`RUN_FIELDS`), which never come from the checkpoint.

    Raises:
        InputError: no readable checkpoint to resume from, or a value the configs refuse.
    """
    from morph_warp.pipeline.config_dicts import config_from_dict

    base = None
    env_given = overrides.get("env") or {}
    if not overrides.get("resume") and "world_count" not in env_given:
        device = overrides.get("device", TrainConfig.device)
        overrides = {**overrides, "env": {**env_given, "world_count": default_world_count(device)}}
    if overrides.get("resume"):
        if overrides.get("init"):
            raise InputError("--init", _INIT_AND_RESUME)
        checkpoint, _ = _resume_checkpoint(Path(overrides["out"]))
        base = {k: v for k, v in checkpoint["config"].items() if k not in RUN_FIELDS}
        base["env"] = saved_env_values(base.get("env"))  # a run resumes in the env it trained in
    elif overrides.get("init"):
        from morph_warp.pipeline.policy import load_policy

        policy = load_policy(init_policy_path(overrides["init"]))
        base = {k: copy.deepcopy(policy.config[k]) for k in ("env", "ppo") if k in policy.config}
        if policy.final_learning_rate is not None:
            base.setdefault("ppo", {})["learning_rate"] = policy.final_learning_rate
    try:
        return config_from_dict(TrainConfig, base, overrides)
    except (TypeError, ValueError) as err:
        raise InputError(None, f"bad configuration: {err}") from None


def _resume_checkpoint(out: Path) -> tuple[dict, Path]:
    from morph_warp.pipeline.checkpoint import CHECKPOINT_NAME, load_latest

    try:
        return load_latest(out)
    except FileNotFoundError:
        raise InputError(out / CHECKPOINT_NAME, "no checkpoint to resume from") from None
    except ValueError as err:
        raise InputError(out, f"no readable checkpoint: {err}") from None


def _check(cfg: TrainConfig) -> None:
    """Refuse unusable settings before anything is read or written."""
    from morph_warp.pipeline.checkpoint import CHECKPOINT_NAME
    from morph_warp.pipeline.validate import validate_config
    from morph_warp.sim.pd_gains import PD_GAIN_TABLES

    validate_config(cfg)

    if not cfg.motions:
        raise InputError("--motions", "no motion files given")
    if cfg.iterations is None and cfg.minutes is None:
        raise InputError("--iterations", "give --iterations N and/or --minutes M")
    if cfg.iterations is not None and cfg.iterations < 0:
        raise InputError("--iterations", f"must be >= 0, got {cfg.iterations}")
    if cfg.minutes is not None and not cfg.minutes > 0:
        raise InputError("--minutes", f"must be > 0, got {cfg.minutes}")
    for name in ("checkpoint_every", "rerun_worlds", "rerun_steps"):
        if getattr(cfg, name) < 1:
            raise InputError("--" + name.replace("_", "-"), f"must be >= 1, got {getattr(cfg, name)}")
    if cfg.seed < 0:
        raise InputError("--seed", f"must be >= 0, got {cfg.seed}")
    if cfg.eval_every < 0:
        raise InputError("--eval-every", f"must be >= 0, got {cfg.eval_every}")
    if not cfg.w_prior >= 0:
        raise InputError("--w-prior", f"must be >= 0, got {cfg.w_prior}")
    if cfg.init is not None and cfg.resume:
        raise InputError("--init", _INIT_AND_RESUME)
    if cfg.env.world_count < 1:
        raise InputError("--worlds", f"must be >= 1, got {cfg.env.world_count}")
    if cfg.env.action_mode not in ("residual", "absolute"):
        raise InputError("--env.action-mode", f"expected residual or absolute, got {cfg.env.action_mode!r}")
    if cfg.env.gains not in PD_GAIN_TABLES:
        raise InputError("--env.gains", f"expected one of {', '.join(sorted(PD_GAIN_TABLES))}, got {cfg.env.gains!r}")
    try:
        cfg.env.solver_steps_per_control
    except ValueError as err:
        raise InputError("--env.physics-hz", str(err)) from None
    if cfg.rerun is not None and Path(cfg.rerun).suffix != ".rrd":
        raise InputError(cfg.rerun, "the --rerun recording must be a .rrd file")
    out = Path(cfg.out)
    if out.exists() and not out.is_dir():
        raise InputError(out, "--out exists and is not a directory")
    if not cfg.resume and (out / CHECKPOINT_NAME).exists():
        raise InputError(out / CHECKPOINT_NAME, "exists: pass --resume to continue that run, or choose another --out")
    check_device(cfg.device)


def init_policy_path(value: str) -> Path:
    """The policy file of ``--init``: ``default`` is the bundled policy, anything else a path."""
    from morph_warp.pipeline.policy import bundled_checkpoint

    if value != "default":
        return Path(value)
    path = bundled_checkpoint()
    if path is None:
        raise InputError("--init", "default: no bundled policy is installed")
    return path


def _load_init_policy(cfg: TrainConfig):
    """The ``--init`` policy (None without it), checked against the run's networks before anything is written:
    InputError when its actor's widths are not ``--ppo.actor-hidden`` or it lacks the normaliser the run uses."""
    import torch

    from morph_warp.pipeline.policy import load_policy

    if cfg.init is None:
        return None
    policy = load_policy(init_policy_path(cfg.init))
    widths = tuple(m.out_features for m in policy.actor_critic.actor if isinstance(m, torch.nn.Linear))[:-1]
    if widths != tuple(cfg.ppo.actor_hidden):
        raise InputError(cfg.init, f"its actor has hidden widths {list(widths)}, not --ppo.actor-hidden {list(cfg.ppo.actor_hidden)}")
    if cfg.ppo.normalize_obs and policy.normalizer is None:
        raise InputError(cfg.init, "has no observation normaliser; give --no-ppo.normalize-obs")
    return policy


def widened_inputs(actor_state: dict, normalizer_state: dict | None, extra: int, sample=None) -> tuple[dict, dict | None]:
    """An actor's state dict (``rl.models.mlp``: first layer ``0.weight`` (H, D), ``0.bias``) and its observation
    normaliser's (``mean``, ``var`` (D,), ``count``) for ``extra`` more observation columns after the D it had: zero
    weights from them, so the actor's output is unchanged for any value there. The normaliser keeps its count (the
    old policy's whole history), which weighs each later update by n / (count + n), so its statistics of the new
    columns would hardly move from where they start: they start as those of ``sample`` (M, extra), e.g. the new
    columns of the reset observations of every world, or else as the identity (mean 0, var 1). The inputs are not
    changed."""
    import torch

    actor = dict(actor_state)
    w = actor["0.weight"]
    actor["0.weight"] = torch.cat([w, w.new_zeros(w.shape[0], extra)], dim=1)
    if normalizer_state is None:
        return actor, None
    norm = dict(normalizer_state)
    mean, var = norm["mean"], norm["var"]
    if sample is None:
        new_mean, new_var = mean.new_zeros(extra), var.new_ones(extra)
    else:
        x = torch.as_tensor(sample).to(device=mean.device, dtype=mean.dtype).reshape(-1, extra)
        new_mean, new_var = x.mean(0), x.var(0, unbiased=False)
    norm["mean"] = torch.cat([mean, new_mean])
    norm["var"] = torch.cat([var, new_var])
    return actor, norm


def _start_from_policy(runner, env, policy, path, log) -> None:
    """Copy the actor weights and the observation normaliser of ``policy`` (from :func:`_load_init_policy`) into
    ``runner`` (the critic and the optimiser keep their fresh state). A policy without lookahead
    (``EnvConfig.lookahead_steps``) starts a run with it through :func:`widened_inputs`. InputError when the env's
    sizes differ otherwise."""
    from morph_warp.kernels.lookahead import lookahead_size

    model = runner.actor_critic
    actor = policy.actor_critic.actor.state_dict()
    normalizer = policy.normalizer.state_dict() if policy.normalizer is not None else None
    extra = model.obs_dim - policy.observation_size
    steps, saved_steps = tuple(env.config.lookahead_steps), tuple(policy.env_config.lookahead_steps)
    widen = (extra > 0 and policy.action_size == model.act_dim and steps and not saved_steps
             and extra == lookahead_size(env.body_count, len(steps)))
    if widen:
        # the runner has reset the env: its observations are every world's reset state
        actor, normalizer = widened_inputs(actor, normalizer, extra, sample=env.obs[:, policy.observation_size:])
    elif (policy.observation_size, policy.action_size) != (model.obs_dim, model.act_dim):
        raise InputError(path, f"its policy sees {policy.observation_size} observations and acts on {policy.action_size} dimensions; "
                               f"this env has {model.obs_dim} and {model.act_dim}")
    elif saved_steps and steps != saved_steps:
        raise InputError(path, f"its policy was trained with --env.lookahead-steps {' '.join(map(str, saved_steps))}, "
                               f"not {' '.join(map(str, steps))}: the columns would mean other frames")
    model.actor.load_state_dict(actor)
    if runner.normalizer is not None:
        runner.normalizer.load_state_dict(normalizer)
    log(f"policy initialised from {path} (its iteration {policy.iteration}, {policy.env_steps:,} env steps)"
        + (f"; its first layer widened by {extra} zero-weight inputs for --env.lookahead-steps {' '.join(map(str, steps))}"
           if widen else ""))


def load_motions(paths, format: str | None = None, fps: float | None = None, max_tilt_deg: float = 10.0) -> list:
    """Read every clip of the motion files ``paths`` and preprocess it (``morph_warp.motion.preprocess``).

    Returns:
        list of preprocessed ``Motion`` clips. Raises InputError for unreadable files.
    """
    return [clip for _, clip in load_motions_by_path(paths, format, fps, max_tilt_deg)]


def load_motions_by_path(paths, format: str | None = None, fps: float | None = None,
                         max_tilt_deg: float = 10.0) -> list[tuple[int, object]]:
    """:func:`load_motions` as (index into ``paths`` of the file, clip) pairs, in the same order."""
    from morph_warp.motion.formats import read_motions
    from morph_warp.motion.preprocess import preprocess

    clips = []
    for i, path in enumerate(paths):
        for clip in read_motions(path, format=format, fps=fps):
            clips.append((i, preprocess(clip, max_tilt_deg=max_tilt_deg)[0]))
    if not clips:
        raise InputError("--motions", "the files hold no clips")
    return clips


def clip_sampling_scale(motion_weights, sources):
    """The env's ``clip_scale`` (C,) float32 from ``--motion-weights`` (one per --motions path) and each clip's path
    index ``sources`` (C,); None when no weights are given or all are equal (the unscaled draw)."""
    import numpy as np

    weights = np.asarray(motion_weights, dtype=np.float32)
    if weights.size == 0 or np.all(weights == weights[0]):
        return None
    return weights[np.asarray(sources, dtype=np.int64)]


def _weight_shares(clip_scale) -> str:
    """``8 x 14 clips, 1 x 256 clips`` (each weight and its clip count, largest weight first)."""
    import numpy as np

    values, counts = np.unique(clip_scale, return_counts=True)
    return ", ".join(f"{v:g} x {n} clips" for v, n in sorted(zip(values.tolist(), counts.tolist()), reverse=True))


def _json_safe(row: dict) -> dict:
    """NaN/inf (e.g. a success rate with no ended episode) as null, so every line is strict JSON."""
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in row.items()}


def _restart_history(path: Path, upto: int | None) -> list[dict]:
    """Keep the history rows of iterations <= ``upto`` (all gone when None); returns them.

    Rows written after the checkpoint a resumed run starts from, and a last line cut short by a
    killed process, are dropped, so the history continues exactly from the checkpoint.
    """
    from morph_warp.atomic import write_text_atomic

    rows = []
    if upto is not None and path.exists():
        for line in path.read_text().splitlines():
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(row, dict) and int(row.get("iteration", 0)) <= upto:
                rows.append(row)
    write_text_atomic(path, "".join(json.dumps(r) + "\n" for r in rows))
    return rows


def _fmt(v, spec: str) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def format_progress(stats: dict, reward_names, target: int | None) -> str:
    """One progress line: iteration, env steps/s, each reward term (unweighted) and the total, success rate,
    MPJPE, hard-negative weight spread (max/min), approx-KL, clip fraction, the mean learning rate of the update's
    Adam steps, seconds since this run's start, and
    the world-steps whose solver capacity overflowed when there were any."""
    it = f"it {stats['iteration']}" + (f"/{target}" if target is not None else "")
    rewards = " ".join(f"{n} {_fmt(stats.get(f'reward/{n}'), '.3g')}" for n in (*reward_names, "total"))
    succ = stats.get("success_rate")
    succ = "-" if succ is None or not math.isfinite(succ) else f"{100.0 * succ:.0f}%"
    return (f"{it} | {_fmt(stats['steps_per_s'], ',.0f')} steps/s | {rewards} | "
            f"success {succ} | mpjpe {_fmt(stats['mpjpe_mm'], '.1f')} mm | "
            f"hard-neg max/min {_fmt(stats['weight_spread'], '.3g')} | "
            f"kl {_fmt(stats.get('approx_kl'), '.2e')} | clipfrac {_fmt(stats.get('clip_fraction'), '.3f')} | "
            f"lr {_fmt(stats.get('learning_rate_mean'), '.1e')} | "
            f"{_fmt(stats.get('elapsed_s'), '.0f')} s"
            + (f" | solver overflow in {stats['overflow_world_steps']:,} world-steps" if stats.get("overflow_world_steps") else ""))


class _StopRequest:
    """Turns the first SIGINT/SIGTERM into a request to stop after the current iteration; a second SIGINT aborts."""

    def __init__(self):
        self.requested = False
        self._previous = {}

    def _handle(self, signum, frame):
        if self.requested and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.requested = True
        print(f"\n{signal.Signals(signum).name}: stopping after this iteration and writing a checkpoint "
              "(Ctrl-C again to abort without one)", file=sys.stderr, flush=True)

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc):
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        return False


def _quiet(*_args, **_kwargs) -> None:
    """The log of ranks other than 0."""


def _evaluate(evaluator, runner, env_cfg) -> dict:
    """``evaluator`` (a ``pipeline.evaluate.ClipEvaluator``, one env for every evaluation of the run) of the runner's
    current networks (mean actions)."""
    import torch

    from morph_warp.pipeline.policy import Policy

    policy = Policy(actor_critic=runner.actor_critic, normalizer=runner.normalizer, env_config=env_cfg, config={},
                    path=None, iteration=runner.iteration, env_steps=runner.env_steps, device=torch.device(runner.device))
    return evaluator(policy)


def _eval_line(what: str, iteration: int, ev: dict) -> str:
    return (f"{what} at iteration {iteration}: {ev['eval/completed']:.0%} of {ev['eval/clips']} clips imitated to the end, "
            f"{ev['eval/survived']:.0%} of their frames survived, MPJPE {ev['eval/mpjpe_mm']:.1f} mm")


def _mean_last(history: list[dict], key: str, n: int = 10) -> float | None:
    vals = [r[key] for r in history[-n:] if isinstance(r.get(key), (int, float)) and math.isfinite(r[key])]
    return sum(vals) / len(vals) if vals else None


def train(cfg: TrainConfig, log=print) -> dict:
    """Run stage 1 training as the module docstring describes.

    Args:
        cfg: the resolved settings (:func:`resolve_config` for a resumed run).
        log: where progress lines go (one per iteration).

    Returns:
        dict with ``iteration``, ``env_steps``, ``interrupted`` (stopped by a signal), ``checkpoint``
        (path), ``metrics`` (what ``metrics.json`` holds; None on ranks other than 0 under torchrun).

    Raises:
        InputError: unusable settings or input files; nothing has been written then.
    """
    from morph_warp.pipeline.distributed import Distributed

    _check(cfg)
    ctx = Distributed.from_env(cfg.device)
    try:
        return _train(cfg, log, ctx)
    finally:
        ctx.close()


def _train(cfg: TrainConfig, log, ctx) -> dict:
    """:func:`train` after the checks, as rank ``ctx.rank`` of ``ctx.world_size``."""
    setup_started = time.perf_counter()
    import numpy as np
    import torch
    import warp as wp

    from morph_warp.atomic import write_text_atomic
    from morph_warp.pipeline.checkpoint import (FORMAT, FORMAT_VERSION, package_versions, remove_stale_temporaries,
                                                save_checkpoint)
    from morph_warp.pipeline.config_dicts import config_to_dict
    from morph_warp.pipeline.curves import plot_curves
    from morph_warp.pipeline.evaluate import ClipEvaluator
    from morph_warp.prior import MotionVAE, PriorReward, train_vae
    from morph_warp.rl.runner import OnPolicyRunner
    from morph_warp.sim.env import ImitationEnv
    from morph_warp.sim.features import pose_feature_slice, reference_feature_deltas
    from morph_warp.sim.reference import build_reference

    main = ctx.is_main
    torch.backends.cuda.matmul.allow_tf32 = bool(cfg.tf32)
    if ctx.active:
        cfg = dataclasses.replace(cfg, device=ctx.device)  # this rank's own GPU
        if not main:
            log = _quiet
    out = Path(cfg.out)
    checkpoint, checkpoint_path = _resume_checkpoint(out) if cfg.resume else (None, None)
    indexed = load_motions_by_path(cfg.motions, cfg.format, cfg.fps, cfg.max_tilt_deg)
    motions = [clip for _, clip in indexed]
    clip_scale = clip_sampling_scale(cfg.motion_weights, [i for i, _ in indexed])
    try:
        reference = build_reference(motions, cfg.env.control_hz)
    except ValueError as err:
        raise InputError("--motions", str(err)) from None
    log(f"{reference.clip_count} clips, {reference.frame_count} frames at {reference.fps:g} Hz")
    init_policy = None if checkpoint else _load_init_policy(cfg)

    # ---- from here on, files are written
    wp.config.enable_backward = False
    start_iteration = int(checkpoint["iteration"]) if checkpoint else 0
    history = []
    if main:
        out.mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(out)
        history = _restart_history(out / "history.jsonl", start_iteration if checkpoint else None)

    deltas = reference_feature_deltas(reference)
    if checkpoint:
        vae = MotionVAE.from_state_dict(checkpoint["vae"]["state_dict"])
        vae_history = list(checkpoint["vae"].get("history", []))
        log(f"resuming from {checkpoint_path} at iteration {start_iteration}; Motion VAE loaded")
    else:
        vae, vae_history = train_vae(deltas, cfg.vae, device=cfg.device, seed=cfg.seed)
        if vae_history:
            last = vae_history[-1]
            log(f"Motion VAE: {len(vae_history)} epochs on {deltas.shape[0]} deltas, loss {last['loss']:.4g} "
                f"(recon {last['recon_loss']:.4g}, kl {last['kl']:.4g})")
    ctx.broadcast_module(vae)  # every rank's prior reward is rank 0's VAE

    # distinct sampling and noise streams for every (seed, resumed-at iteration)
    run_seed = cfg.seed + start_iteration
    env_cfg = dataclasses.replace(cfg.env, seed=(run_seed + ctx.rank) % 200_000, auto_reset=True)  # the runner needs resets
    env = ImitationEnv(reference, env_cfg, device=cfg.device, clip_scale=clip_scale)
    if clip_scale is not None:
        log(f"clip draws scaled by --motion-weights: {_weight_shares(clip_scale)}")
    if checkpoint:
        saved = checkpoint["env"]
        if list(saved["clip_names"]) == list(reference.names):
            env.weights.copy_(saved["weights"].to(env.weights.device))
        else:
            log("the clips differ from the checkpoint's: hard-negative weights start again at 1")
    extra = []
    if cfg.w_prior > 0:
        extra.append(("prior", cfg.w_prior, PriorReward(vae, pose_feature_slice(env.body_count))))
    torch.manual_seed(run_seed)
    hooks = {}
    if ctx.active:
        hooks = {"grad_hook": ctx.average_gradients, "kl_hook": ctx.mean, "normalizer_update": ctx.update_normalizer}
    runner = OnPolicyRunner(env, cfg.ppo, extra_rewards=extra, **hooks)
    if checkpoint:
        runner.load_state_dict(checkpoint["runner"])
        saved_ppo = checkpoint["config"].get("ppo", {})
        saved_lr = saved_ppo.get("learning_rate")
        to_fixed = cfg.ppo.desired_kl is None and saved_ppo.get("desired_kl") is not None
        if saved_lr is not None and (float(saved_lr) != float(cfg.ppo.learning_rate) or to_fixed):
            # a learning rate given at resume replaces the one the optimiser state carries, and so does a run that
            # resumes with a fixed rate (--ppo.desired-kl none) after an adaptive one (it runs at the configured rate,
            # not at the last adapted one)
            runner.ppo.learning_rate = float(cfg.ppo.learning_rate)
            for group in runner.ppo.optimizer.param_groups:
                group["lr"] = float(cfg.ppo.learning_rate)
    elif init_policy is not None:
        _start_from_policy(runner, env, init_policy, cfg.init, log)
    if ctx.active:
        ctx.broadcast_module(runner.actor_critic)
        if runner.normalizer is not None:
            ctx.broadcast_module(runner.normalizer)
        torch.manual_seed(run_seed + ctx.rank)  # each rank its own action noise and minibatch shuffles

    def payload() -> dict:
        return {
            "format": FORMAT, "format_version": FORMAT_VERSION,
            "iteration": runner.iteration, "env_steps": runner.env_steps, "seed": cfg.seed,
            "runner": runner.state_dict(),
            "vae": {"state_dict": vae.state_dict(), "config": config_to_dict(cfg.vae), "history": vae_history},
            "env": {"weights": env.weights, "clip_names": list(reference.names)},
            "config": config_to_dict(cfg),
            "versions": package_versions(),
        }

    # a run started with --init (this one, or the one it resumes) first trains only its fresh critic
    from_policy = cfg.init is not None or bool(checkpoint and checkpoint["config"].get("init"))
    critic_only_until = cfg.init_critic_iterations if from_policy else 0
    if runner.iteration < critic_only_until:
        log(f"iterations {runner.iteration + 1}-{critic_only_until}: only the critic is trained")
    ckpt_path = out / "checkpoint.pt"
    last_eval, last_eval_iteration = None, None
    evaluator = ClipEvaluator(reference, device=cfg.device, batch=4096, seed=cfg.seed)  # its env is built at first use
    saved_at = start_iteration if checkpoint else None
    started = time.perf_counter()
    setup_s = started - setup_started
    log(f"set up in {setup_s:.1f} s (clips, Motion VAE, env, learner)"
        + (f"; training for {cfg.minutes:g} min from now" if cfg.minutes is not None else ""))
    deadline = None if cfg.minutes is None else started + 60.0 * cfg.minutes
    interrupted = False
    with (open(out / "history.jsonl", "a") if main else contextlib.nullcontext()) as hist_file, _StopRequest() as stop:
        while cfg.iterations is None or runner.iteration < cfg.iterations:
            steps_before = runner.env_steps
            stats = runner.run_iteration(train_actor=runner.iteration >= critic_only_until)
            if ctx.active:
                ctx.sum_clip_counts(env.clip_ended, env.clip_failed)
                runner.env_steps = steps_before + ctx.sum_int(runner.env_steps - steps_before)
                stats = ctx.reduce_stats(stats)
                stats["env_steps"] = runner.env_steps
            env.update_hard_negative_weights()
            stats["overflow_world_steps"] = ctx.sum_int(env.take_overflow_steps())
            w = env.weights
            stats["weight_min"], stats["weight_max"] = float(w.min()), float(w.max())
            stats["weight_spread"] = stats["weight_max"] / stats["weight_min"]
            stats["elapsed_s"] = time.perf_counter() - started
            if main and cfg.eval_every and runner.iteration % cfg.eval_every == 0:
                eval_started = time.perf_counter()
                last_eval = _evaluate(evaluator, runner, env_cfg)
                last_eval_iteration = runner.iteration
                stats.update({k: v for k, v in last_eval.items() if k != "eval/per_clip"})
                stats["eval_s"] = time.perf_counter() - eval_started
                log(_eval_line("eval", runner.iteration, last_eval))
            row = _json_safe(stats)
            if main:
                history.append(row)
                hist_file.write(json.dumps(row) + "\n")
                hist_file.flush()
            log(format_progress(row, runner.reward_names, cfg.iterations))
            if runner.iteration % cfg.checkpoint_every == 0:
                if main:
                    save_checkpoint(out, payload())
                saved_at = runner.iteration
            # every rank stops after the same iteration
            stop_now, time_up = ctx.any_flags([stop.requested, deadline is not None and time.perf_counter() >= deadline])
            if stop_now:
                interrupted = True
                break
            if time_up:
                break
        if saved_at != runner.iteration and main:
            save_checkpoint(out, payload())
    wall = time.perf_counter() - started
    if ctx.active:
        state = [*runner.actor_critic.state_dict().values(),
                 *([] if runner.normalizer is None else runner.normalizer.state_dict().values()), env.weights]
        digests = ctx.gather_digests(state)
        if not main:
            ctx.barrier()  # rank 0 writes the outputs and records the rollouts meanwhile
            return {"iteration": runner.iteration, "env_steps": runner.env_steps, "interrupted": interrupted,
                    "checkpoint": str(out / "checkpoint.pt"), "metrics": None}

    # the final networks evaluated too, so that metrics.json tells how good the policy that was saved is (skipped
    # after Ctrl-C, which wants a quick stop, and in runs shorter than one evaluation period)
    if (main and cfg.eval_every and not interrupted and runner.iteration % cfg.eval_every != 0
            and runner.iteration - start_iteration >= cfg.eval_every):
        last_eval = _evaluate(evaluator, runner, env_cfg)
        last_eval_iteration = runner.iteration
        log(_eval_line("final eval", runner.iteration, last_eval))
    weights = env.weights.detach().cpu().numpy()
    metrics = {
        "iteration": runner.iteration, "env_steps": runner.env_steps, "wall_s_this_run": wall,
        "setup_s_this_run": setup_s,
        "iterations_this_run": runner.iteration - start_iteration, "interrupted": interrupted,
        "clips": reference.clip_count, "worlds": env.world_count, "device": cfg.device,
        "last": history[-1] if history else None,
        "mean_last_10": {k: _mean_last(history, k) for k in
                         ("success_rate", "mpjpe_mm", "reward/total", "episode_length", "steps_per_s", "approx_kl", "clip_fraction")},
        "hard_negative_weights": {"min": float(weights.min()), "max": float(weights.max()), "mean": float(np.mean(weights))},
        "last_eval": last_eval,
        "last_eval_iteration": last_eval_iteration,
        "checkpoint": str(ckpt_path),
    }
    if ctx.active:
        metrics.update({"ranks": ctx.world_size, "worlds_all_ranks": env.world_count * ctx.world_size,
                        "rank_state_digests": digests})
        if len(set(digests)) != 1:
            log(f"warning: the ranks' final states differ ({len(set(digests))} distinct digests)")
    write_text_atomic(out / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    if history:
        plot_curves(history, out / "curves.png")
    log(f"wrote {ckpt_path}, {out / 'metrics.json'}" + (f", {out / 'curves.png'}" if history else ""))
    if cfg.rerun is not None:
        from morph_warp.pipeline.recording import trace_rollout, write_rrd

        worlds = range(min(cfg.rerun_worlds, env.world_count))
        trace = trace_rollout(env, runner.act_inference, cfg.rerun_steps, worlds, extra_rewards=runner.extra_rewards)
        write_rrd(trace, cfg.rerun)
        log(f"wrote {cfg.rerun} ({len(worlds)} worlds x {cfg.rerun_steps} steps)")
    ctx.barrier()
    return {"iteration": runner.iteration, "env_steps": runner.env_steps, "interrupted": interrupted,
            "checkpoint": str(ckpt_path), "metrics": metrics}
