"""Motion Physics Refinement with imitation selection: what ``morph-warp refine`` does.

Flow of :func:`refine_motions` (every clip, in batches of parallel simulated worlds):
  the input clips (Z-up metres, any frame rate) -> preprocessing (paper's Alg. 1: tilt correction,
  frame 0 onto the floor; the tilt threshold training used) -> reference clips at the policy rate
  (resampled, retargeted onto the SMPL humanoid by inverse kinematics: ``sim.reference``) ->
  ``ImitationEnv`` in evaluation mode (no automatic resets, no hard-negative sampling, starts at the
  first frame) -> world w starts at the first frame of its clip and follows the policy's *mean*
  action for ``length - 1`` policy steps; the simulated body transforms are recorded at every frame
  the world is still inside its clip (worlds that reach their end are held at the last frame by the
  env while the batch's longer clips go on) -> a world whose env ``terminated`` fires (MPJPE above
  the env's ``max_mpjpe_m``, or a non-finite state) has *failed*: its frames before that step are
  kept and the clip is never accepted -> the simulated motion (body j is SMPL joint j; local
  rotations from the body orientations) resampled back to the input's frame rate -> imitation
  selection: MPJPE (mm, ``metrics.mpjpe_mm``) between the preprocessed input and the refined motion;
  below ``tau`` (metres) keeps the refined motion (``accepted``), else the input. IFR is the share of
  clips not accepted. Metrics (``metrics.motion_metrics``) of the input, the refined and the selected
  motion are computed on the CPU.

Long clips (longer than ``chunk_s`` at the policy rate) are simulated in overlapping chunks, each
a world of its own started from the reference state at its first frame, and stitched back into one
simulation per clip before the selection (``pipeline.chunks``): the device then holds at most
worlds x chunk frames of trajectory, whatever the clips' lengths. A run in which no clip is longer
than a chunk is the same computation as without chunking. When building the env or simulating
runs out of memory, the number of parallel worlds is halved and the simulation starts over
(``pipeline.batching``), with a one-line warning; the result is the one ``batch`` = that number gives.

Nothing is sampled (the policy's mean action, fixed starts): on the CPU the same inputs,
checkpoint, batch size, chunking, seed and device give bitwise identical outputs (``tests/test_refine.py``).
On CUDA that also needs the simulator's kernels to be reproducible, which is not verified here.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from morph_warp.errors import InputError
from morph_warp.pipeline.chunks import DEFAULT_CHUNK_S, DEFAULT_OVERLAP_S

DEFAULT_TAU_M = 0.5
# worlds of a batch when the user gives none: a GPU keeps gaining from more worlds up to thousands
# (benchmarks/RESULTS.md, env throughput on an H100: 1,024 worlds step at 38% of the rate of 16,384), a CPU core does
# not: Warp runs a CPU kernel on one core, so on CPU smaller batches spread over worker processes use the other cores
# (200 ten-second clips on 2 cores: 273 s with batches of 64 in 2 processes, 400 s as one batch of 200, the same
# output to the bit; benchmarks/RESULTS.md)
BATCH_BY_DEVICE = {"cuda": 4096, "cpu": 64}
BATCH_DEFAULT_TEXT = f"{BATCH_BY_DEVICE['cuda']} with --device cuda, {BATCH_BY_DEVICE['cpu']} on cpu"
# input formats whose files are Y-up (HumanML3D, MDM, features263, BVH); the rest are Z-up
Y_UP_FORMATS = frozenset({"humanml3d", "mdm", "features263", "bvh"})
METRIC_KEYS = ("penetrate_mm", "float_mm", "skate_mm", "pfc", "jitter", "bone_std_mm")
_NO_FAILURE = 1 << 30
# how many policy steps pass between checks whether every world of a batch is done (a host sync on CUDA)
_DONE_CHECK_EVERY = 8


def default_batch(device: str) -> int:
    """Clips simulated together on ``device`` when the user gives no batch (:data:`BATCH_BY_DEVICE`)."""
    return BATCH_BY_DEVICE["cuda" if str(device).startswith("cuda") else "cpu"]


@dataclass
class SimulatedClip:
    """The simulation of one clip at the policy rate.

    Attributes:
        body_q: (F, 24, 7) float32 simulated body transforms (px, py, pz, qx, qy, qz, qw), world Z-up m,
            frame 0 the reference's first frame; F = the clip's length at the policy rate, or the
            frames before the failing step.
        failed: the env terminated the world before the clip's end.
        reference_pos: (L, 24, 3) float32 reference body origins at the policy rate (L = clip length).
        terms: optional (F, K + 1) float32 reward terms (the env's K unweighted ``term_names``: rot, pos, vel,
            angvel, energy, slip; then the weighted total) of the step that produced each frame (zeros at frame 0).
        mpjpe_m: optional (F,) float32 env MPJPE (metres) of each frame (0 at frame 0).
    """

    body_q: np.ndarray
    failed: bool
    reference_pos: np.ndarray
    terms: np.ndarray | None = None
    mpjpe_m: np.ndarray | None = None


@dataclass
class RefineResult:
    """What :func:`refine_motions` returns.

    Attributes:
        clips: one ``morph_warp.motion.formats.refined.RefinedClip`` per input clip (Z-up).
        inputs: the input Motions as given.
        simulated: the per-clip simulations (policy rate), in input order.
        tau_m: the imitation-selection threshold used (metres).
        control_hz: the policy rate (Hz).
        timings: wall seconds of ``prepare_s`` (with ``prebuild_s``, the humanoid worlds built meanwhile, or 0),
            ``env_build_s``, ``simulate_s``, ``input_metrics_wait_s`` (waiting for
            the input metrics after the simulation), ``metrics_s`` (selection), ``total_s``; and the per-clip work of
            the host stages summed over clips, wherever it ran: ``prepare_compute_s``, ``input_metrics_compute_s``,
            ``metrics_compute_s`` (over the worker count, the stage's wall time if the pool cost nothing;
            ``input_metrics_compute_s`` is 0 when ``refine_motions`` was given ``metrics_before``).
        settings: run settings (checkpoint, device, batch, worlds, chunking, seed...) for the output file's metadata.
        stats: simulation sizes: ``worlds`` (parallel worlds of the env that ran), ``units`` (clips and
            chunks simulated), ``chunked_clips`` (clips cut into chunks), ``trajectory_frames`` (most
            body-transform frames held on the device at once, frames x worlds of a batch's buffer),
            ``oom_retries`` (times the worlds were halved after running out of memory), ``simulate_parts``
            (``start_s``, ``first_step_s``, ``download_s``, ``steps``, ``batches`` of the simulation in this process; see
            ``simulate``).
    """

    clips: list
    inputs: list
    simulated: list
    tau_m: float
    control_hz: float
    timings: dict
    settings: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)

    def selected_motions(self) -> list:
        """The selected motion of each clip: the refined Motion when accepted, else the input as given."""
        return [c.refined_motion() if c.accepted else m for c, m in zip(self.clips, self.inputs)]

    def summary(self) -> dict:
        """Counts, IFR, mean MPJPE and mean metrics before/after (see :func:`summarize`)."""
        return summarize(self.clips, self.tau_m)

    def simulated_seconds(self) -> float:
        """Seconds of motion simulated (frames actually stepped, at the policy rate); after retries
        (``pipeline.retry``) over every pass, ``stats["simulated_motion_s"]``."""
        if "simulated_motion_s" in self.stats:
            return float(self.stats["simulated_motion_s"])
        return float(sum(s.body_q.shape[0] for s in self.simulated)) / self.control_hz


def _mean(values) -> float | None:
    vals = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return sum(vals) / len(vals) if vals else None


def summarize(clips, tau_m: float) -> dict:
    """Summary of refined clips.

    Returns:
        dict: ``clips``, ``accepted``, ``rejected``, ``failed`` (counts), ``ifr`` (rejected / clips),
        ``tau_m``, ``mpjpe_mm_accepted`` and ``mpjpe_mm_all`` (means, None when empty), and
        ``before`` / ``after`` / ``refined_accepted`` — means of each metric in ``METRIC_KEYS`` over
        all clips' inputs / selected motions / the accepted clips' refined motions.
    """
    n = len(clips)
    accepted = [c for c in clips if c.accepted]
    return {
        "clips": n,
        "accepted": len(accepted),
        "rejected": n - len(accepted),
        "failed": sum(1 for c in clips if c.failed),
        "ifr": (n - len(accepted)) / n if n else None,
        "tau_m": float(tau_m),
        "mpjpe_mm_accepted": _mean(c.mpjpe_mm for c in accepted),
        "mpjpe_mm_all": _mean(c.mpjpe_mm for c in clips),
        "before": {k: _mean(c.metrics_before.get(k) for c in clips) for k in METRIC_KEYS},
        "after": {k: _mean(c.metrics_after.get(k) for c in clips) for k in METRIC_KEYS},
        "refined_accepted": {k: _mean(c.metrics_after.get(k) for c in accepted) for k in METRIC_KEYS},
    }


# ------------------------------------------------------------------------------------------ validation


def read_inputs(paths, format: str | None = None, fps: float | None = None) -> list:
    """Every clip of the motion files ``paths`` (``morph_warp.motion.formats.read_motions``).

    Raises:
        InputError: unreadable files, no clips, or a clip shorter than the 4 frames the metrics need.
    """
    from morph_warp.metrics.physical import MIN_FRAMES
    from morph_warp.motion.formats import read_motions

    clips = []
    for path in paths:
        for clip in read_motions(path, format=format, fps=fps):
            if clip.frame_count < MIN_FRAMES:
                raise InputError(path, f"clip {clip.name!r} has {clip.frame_count} frames; refine needs at least {MIN_FRAMES}")
            clips.append(clip)
    if not clips:
        raise InputError(None, "the input files hold no clips")
    return clips


def input_up_axis(motions) -> str:
    """The up axis of the files the clips came from: "Y" for HumanML3D, MDM, features263, BVH and
    Y-up refine outputs, "Z" for the others (AMASS, ours). InputError when the clips mix the two."""
    axes = set()
    for m in motions:
        src = m.source or {}
        axes.add(src["up_axis"] if src.get("up_axis") in ("Y", "Z") else ("Y" if src.get("format") in Y_UP_FORMATS else "Z"))
    if len(axes) > 1:
        raise InputError("--keep-convention", "the inputs mix Y-up and Z-up formats; refine them separately")
    return axes.pop() if axes else "Z"


# ---------------------------------------------------------------------------------------- simulation


def _env_config(policy, world_count: int, seed: int):
    """The policy's env config for simulating clips from frame 0. A clip fails when its mean body error passes
    ``max_mpjpe_m``; the per-body bound ``max_body_error_m`` and the judging about the root ``max_root_drift_m`` only
    end training episodes (PHC likewise trains with a bound on the worst body and evaluates with one on the mean)."""
    return dataclasses.replace(policy.env_config, world_count=int(world_count), auto_reset=False, hard_negative=False,
                               random_start=False, max_body_error_m=None, max_root_drift_m=None, seed=int(seed) % 200_000)


def _simulate_batch(env, policy, clips: np.ndarray, count: int, record: bool, progress=None,
                    times: dict | None = None) -> list[SimulatedClip]:
    """Simulate worlds 0..count-1 on ``clips`` (the rest of the worlds repeat a clip and are ignored).

    Every ``_DONE_CHECK_EVERY`` steps the host checks which worlds are done (past their clip's end or
    failed): ``progress(newly_done)`` is told, and the batch stops once all are.

    ``times``: optional dict that gets ``start_s`` (wall seconds of ``env.start_clips``, device synchronised),
    ``first_step_s`` (wall seconds of the first policy step, device synchronised:
    on CUDA the env's graph capture, and in a fresh process the loading of every kernel module) and ``download_s``
    (the trajectory's copy to the host and its split into clips) added to it, ``steps`` (policy steps run) and
    ``batches`` (1 a call).
    """
    import torch
    import warp as wp

    ref = env.reference
    n, b = env.world_count, env.body_count
    lengths = ref.clip_length[clips].astype(np.int64)
    steps = int(lengths[:count].max())
    t_start = time.perf_counter()
    obs = env.start_clips(clips)
    device = obs.device
    if times is not None:
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        times["start_s"] = times.get("start_s", 0.0) + time.perf_counter() - t_start
    length_t = torch.as_tensor(lengths, device=device)
    real = torch.arange(n, device=device) < count
    fail_step = torch.full((n,), _NO_FAILURE, dtype=torch.int64, device=device)
    body = torch.empty((steps, n, b, 7), dtype=torch.float32, device=device)
    body[0] = wp.to_torch(env.state.body_q).view(n, b, 7)
    if record:
        terms = torch.zeros((steps, n, len(env.term_names) + 1), dtype=torch.float32, device=device)
        mpjpe = torch.zeros((steps, n), dtype=torch.float32, device=device)
    last, reported = 0, 0
    for k in range(1, steps):
        if k == 1 and times is not None:
            t_first = time.perf_counter()
        actions = torch.nan_to_num(policy.act(obs), nan=0.0, posinf=0.0, neginf=0.0)
        obs, reward, _ = env.step(actions)
        if k == 1 and times is not None:
            if device.type == "cuda":
                torch.cuda.synchronize(device)
            times["first_step_s"] = times.get("first_step_s", 0.0) + time.perf_counter() - t_first
        body[k] = wp.to_torch(env.state.body_q).view(n, b, 7)
        if record:
            terms[k, :, :-1] = env.terms
            terms[k, :, -1] = reward
            mpjpe[k] = env.mpjpe
        newly = (env.terminated != 0) & (fail_step == _NO_FAILURE) & (k <= length_t - 1)
        fail_step = torch.where(newly, torch.full_like(fail_step, k), fail_step)
        last = k
        if k % _DONE_CHECK_EVERY == 0:
            running = int(((fail_step == _NO_FAILURE) & (length_t - 1 > k) & real).sum())
            if progress is not None and count - running > reported:
                progress(count - running - reported)
                reported = count - running
            if running == 0:
                break
    if progress is not None and count > reported:
        progress(count - reported)
    t_download = time.perf_counter()
    body_np = body[: last + 1].cpu().numpy()
    fail_np = fail_step.cpu().numpy()
    terms_np = terms[: last + 1].cpu().numpy() if record else None
    mpjpe_np = mpjpe[: last + 1].cpu().numpy() if record else None
    out = []
    for w in range(count):
        failed = bool(fail_np[w] != _NO_FAILURE)
        kept = int(fail_np[w]) if failed else int(lengths[w])
        start = int(ref.clip_start[clips[w]])
        out.append(SimulatedClip(
            body_q=body_np[:kept, w].copy(),
            failed=failed,
            reference_pos=ref.body_pos[start:start + int(lengths[w])].copy(),
            terms=None if terms_np is None else terms_np[:kept, w].copy(),
            mpjpe_m=None if mpjpe_np is None else mpjpe_np[:kept, w].copy(),
        ))
    if times is not None:
        times["download_s"] = times.get("download_s", 0.0) + time.perf_counter() - t_download
        times["steps"] = times.get("steps", 0) + last
        times["batches"] = times.get("batches", 0) + 1
    return out


def _batch_clips(ids: np.ndarray, worlds: int) -> np.ndarray:
    """(worlds,) int32 clip of every world for a batch of clip ids: the spare worlds repeat the first clip."""
    return np.concatenate([ids, np.full(worlds - len(ids), ids[0])]).astype(np.int32)


def _check_policy_fits(env, policy) -> None:
    if (env.observation_size, env.action_size) != (policy.observation_size, policy.action_size):
        raise InputError(policy.path, f"the policy takes {policy.observation_size} observations and gives {policy.action_size} "
                                      f"actions; this humanoid has {env.observation_size} and {env.action_size}")


def simulation_worlds(batch: int, clip_count: int, world_count: int | None = None) -> int:
    """Worlds of :func:`simulate`'s env for ``clip_count`` clips at most ``batch`` at a time: ``world_count`` when
    given, else min(batch, clip count) (at least 1)."""
    if world_count is not None:
        return max(1, int(world_count))
    return max(1, min(int(batch), int(clip_count)))


def simulation_env(reference, policy, device, worlds: int, seed: int, humanoid_worlds=None):
    """The env :func:`simulate` runs ``reference`` in: ``worlds`` worlds of the policy's env config for
    simulating from frame 0 (:func:`_env_config`), built with Warp's backward passes off (nothing here
    differentiates); in ``humanoid_worlds`` (:func:`simulation_humanoid_worlds` of the same policy, device and world
    count) when given. Raises InputError when the policy does not fit it."""
    import warp as wp

    from morph_warp.sim.env import ImitationEnv

    wp.config.enable_backward = False
    env = ImitationEnv(reference, _env_config(policy, worlds, seed), device=device, humanoid_worlds=humanoid_worlds)
    _check_policy_fits(env, policy)
    return env


def simulation_humanoid_worlds(policy, device, worlds: int):
    """The humanoid worlds (model and solver) of :func:`simulation_env` for ``worlds`` worlds, which need no clip:
    ``refine_motions(prebuild_worlds=True)`` builds them while the worker processes prepare the clips."""
    import warp as wp

    from morph_warp.sim.env import build_env_worlds

    wp.config.enable_backward = False
    return build_env_worlds(_env_config(policy, worlds, 0), device)


def simulate_batch_alone(reference, policy, device: str, worlds: int, seed: int, record: bool) -> tuple[list[SimulatedClip], int]:
    """One batch of :func:`simulate` in an env of its own: every clip of ``reference`` (at most ``worlds``)
    in an env of ``worlds`` worlds. A worker process of :func:`simulate` runs this; its results equal those
    of the batch in a single-process run with the same world count (the env's worlds restart from their
    reference states at each batch, so an env that simulated other batches before gives the same numbers).
    Returns (its SimulatedClips, world-steps whose solver capacity overflowed)."""
    import torch

    torch.set_num_threads(1)  # one core per worker: the pool's processes share the machine
    env = simulation_env(reference, policy, device, worlds, seed)
    ids = np.arange(reference.clip_count)
    clips = _simulate_batch(env, policy, _batch_clips(ids, worlds), len(ids), record)
    return clips, env.take_overflow_steps()


def _simulate_batches_in_pool(pool, reference, policy, device, worlds: int, batches: list[np.ndarray], seed: int,
                              record: bool, progress=None) -> tuple[list[SimulatedClip], int]:
    """Every batch (clip ids) of ``reference`` in the worker processes of ``pool`` (a ``clip_workers.ClipPool``),
    one env per batch; ``progress(clips)`` hears each finished batch.
    Returns (SimulatedClips in clip order, overflowed world-steps over all batches)."""
    from morph_warp.sim.reference import select_clips

    jobs = [(select_clips(reference, ids), policy, device, worlds, seed, record) for ids in batches]
    sizes = iter([len(ids) for ids in batches])
    done = pool.map(simulate_batch_alone, jobs, None if progress is None else (lambda: progress(next(sizes))))
    return [clip for batch, _ in done for clip in batch], sum(overflow for _, overflow in done)


def _pool_simulates(pool, device, batch, worlds: int, units: int) -> bool:
    """Whether :func:`simulate` runs ``units`` in batches in the worker processes of ``pool`` (on CPU, with two
    workers or more and two batches or more of ``min(worlds, batch)``) instead of in one env in this process."""
    step = min(int(worlds), max(1, int(batch)))
    return pool is not None and pool.workers > 1 and str(device) == "cpu" and int(units) > step


def simulate(reference, policy, device="cpu", batch: int | None = None, seed: int = 0, record: bool = False,
             progress=None, world_count: int | None = None, pool=None, env=None,
             humanoid_worlds=None, on_env_built=None) -> tuple[list[SimulatedClip], dict]:
    """Simulate every clip of ``reference`` from its first frame with the policy's mean action.

    Args:
        reference: ``sim.reference.ReferenceClips`` at the policy's control rate.
        policy: a ``pipeline.policy.Policy``.
        device: simulation device ("cpu", "cuda", "cuda:N").
        batch: worlds simulated in parallel (the env has min(batch, clip count) worlds); None: the device's
            default (:func:`default_batch`).
        seed: seed of the env's random stream.
        record: also keep the reward terms and env MPJPE of every frame (for a rerun recording).
        progress: optional ``fn(newly_done)`` told how many more clips finished simulating (every few steps).
        world_count: worlds of the env (default min(batch, clip count)); a shard of a sharded run
            passes the unsharded run's, so its batches are simulated exactly as there
            (``pipeline.shards``). Batches of fewer clips repeat their first clip in the spare worlds.
        pool: optional ``clip_workers.ClipPool``. On CPU, with more than one process and more than one batch,
            the batches are simulated in its processes at once, each in an env of the same world count
            (:func:`simulate_batch_alone`): the same results as in this process (bit for bit in the tests;
            the workers run the policy on one torch thread, which would matter only if torch's CPU matrix
            products rounded differently by thread count), in about 1/processes of the time (Warp runs a
            CPU kernel on one core). ``env_build_s`` is then 0 and the builds are in ``simulate_s``.
        env: optional env of :func:`simulation_env` for these ``reference``, ``policy``, world count and ``seed``,
            built by an earlier call and used again (``env_build_s`` 0): its worlds restart from their reference
            states at each batch, so the results equal those of a new env (training's evaluations keep one).
        humanoid_worlds: optional :func:`simulation_humanoid_worlds` (not yet stepped) for the new env, used when
            their world count is this call's (else ignored); ``env_build_s`` is then the rest of the build.
        on_env_built: optional ``fn()`` called once the env is built, before the first step (on the pool's path,
            before the batches are handed to its processes).

    Returns:
        (one SimulatedClip per clip in reference order, {``env_build_s``, ``simulate_s`` (wall seconds),
        ``worlds`` (of the env), ``trajectory_frames`` (most frames x worlds of body transforms one
        batch held on the device), ``overflow_world_steps`` (world-steps whose solver constraint or
        contact capacity overflowed, over every world of the env: spare worlds and worlds held at their
        clip's end count too), ``simulate_parts`` (in this process: ``start_s``, ``first_step_s``, ``download_s``,
        ``steps`` and ``batches`` summed over the batches, see :func:`_simulate_batch`; empty when the pool simulated)}).

    Raises:
        InputError: the checkpoint's policy does not fit the environment's observations or actions.
    """
    import warp as wp

    wp.config.enable_backward = False
    batch = default_batch(device) if batch is None else batch
    clip_count = reference.clip_count
    worlds = simulation_worlds(batch, clip_count, world_count)
    step = min(worlds, max(1, int(batch)))
    batches = [np.arange(start, min(start + step, clip_count)) for start in range(0, clip_count, step)]
    buffer_frames = max((int(reference.clip_length[ids].max()) * worlds for ids in batches), default=0)  # _simulate_batch's buffer
    t0 = time.perf_counter()
    built = on_env_built or (lambda: None)
    if _pool_simulates(pool, device, batch, worlds, clip_count):
        built()
        results, overflow = _simulate_batches_in_pool(pool, reference, policy, device, worlds, batches, seed, record,
                                                      progress)
        return results, {"env_build_s": 0.0, "simulate_s": time.perf_counter() - t0, "worlds": worlds,
                         "trajectory_frames": buffer_frames, "overflow_world_steps": overflow, "simulate_parts": {}}
    if env is None:
        if humanoid_worlds is not None and humanoid_worlds.world_count != worlds:
            humanoid_worlds = None
        env = simulation_env(reference, policy, device, worlds, seed, humanoid_worlds)
    elif (env.world_count, env.reference.clip_count) != (worlds, clip_count):
        raise ValueError(f"the given env has {env.world_count} worlds and {env.reference.clip_count} clips; this call "
                         f"needs {worlds} and {clip_count}")
    t1 = time.perf_counter()
    built()
    results: list[SimulatedClip] = []
    times: dict = {}
    for ids in batches:
        results += _simulate_batch(env, policy, _batch_clips(ids, worlds), len(ids), record, progress, times)
    t2 = time.perf_counter()
    return results, {"env_build_s": t1 - t0, "simulate_s": t2 - t1, "worlds": worlds, "trajectory_frames": buffer_frames,
                     "overflow_world_steps": env.take_overflow_steps(), "simulate_parts": times}


# ----------------------------------------------------------------------------------- selection, metrics


def local_rotations(global_rotations: np.ndarray, parents) -> np.ndarray:
    """Local joint rotations (T, J, 4) xyzw from global ones (T, J, 4): conj(G_parent) * G_j (root: G_0)."""
    from morph_warp.motion import quat

    g = quat.normalize(np.asarray(global_rotations, np.float64))
    local = g.copy()
    parents = np.asarray(parents)
    child = np.nonzero(parents >= 0)[0]
    local[:, child] = quat.multiply(quat.conjugate(g[:, parents[child]]), g[:, child])
    return local


def refined_motion(sim: SimulatedClip, control_hz: float, fps: float, frames: int, name: str = "", condition: str = ""):
    """The simulated motion at the input's rate, as (Motion on the SMPL neutral skeleton, body_q (T', 24, 7),
    its forward kinematics (global rotations (T', 24, 4), positions (T', 24, 3)), float64).

    The body orientations give the local rotations and body 0 the root translation at the policy
    rate; they are resampled to ``fps`` (slerp / linear, ``motion.resample``) and the joints are their
    forward kinematics (at the policy rate these are the simulated body origins). A complete clip
    has exactly ``frames`` frames (the last one held or the extra one dropped where the two rates'
    frame counts round differently); a failed one at most ``frames``.
    """
    from morph_warp.motion.kinematics import forward_kinematics
    from morph_warp.motion.motion import Motion
    from morph_warp.motion.resample import resample
    from morph_warp.motion.skeleton import smpl_skeleton

    sk = smpl_skeleton()
    q = np.asarray(sim.body_q, np.float64)
    m30 = Motion(joints=q[..., :3], fps=control_hz, rotations=local_rotations(q[..., 3:7], sk.parents),
                 root_translation=q[:, 0, :3], skeleton=sk)
    m = resample(m30, fps) if abs(fps - control_hz) > 1e-9 else m30
    count = min(frames, m.frame_count) if sim.failed else frames
    idx = np.minimum(np.arange(count), m.frame_count - 1)
    rotations, root = m.rotations[idx].astype(np.float64), m.root_translation[idx].astype(np.float64)
    g, p = forward_kinematics(rotations, root, sk)
    motion = Motion(joints=p, fps=fps, rotations=rotations, root_translation=root, skeleton=sk, name=name, condition=condition)
    return motion, np.concatenate([p, g], axis=-1).astype(np.float32), (g, p)


def _metrics_or_none(motion, device: str = "cpu", fk=None) -> dict | None:
    from morph_warp.metrics import motion_metrics
    from morph_warp.metrics.physical import MIN_FRAMES

    return motion_metrics(motion, device=device, fk=fk) if motion.frame_count >= MIN_FRAMES else None


def prepare_reference(motion, max_tilt_deg: float, control_hz: float):
    """(preprocessed motion, its reference arrays at ``control_hz`` (``sim.reference.prepare_clip``, as float32)) of
    one input clip (``motion.preprocess``): what the simulation needs.

    The reference arrays leave as float32, the precision ``sim.reference.join_clips`` keeps of them anyway (so the
    reference is the same bit for bit): from a worker process they cross a pipe to the parent, which unpickles
    every clip's alone, and in float64 a 10 s clip's were 1.1 MB (benchmarks/RESULTS.md)."""
    from morph_warp.motion.preprocess import preprocess
    from morph_warp.sim import reference

    pre = preprocess(motion, max_tilt_deg=max_tilt_deg)[0]
    return pre, {k: v.astype(np.float32) for k, v in reference.prepare_clip(pre, control_hz).items()}


def input_metrics(motion, metric_device: str = "cpu") -> dict:
    """``metrics.motion_metrics`` of an input clip as given (the "before" of the report), on ``metric_device``."""
    from morph_warp.metrics import motion_metrics

    return motion_metrics(motion, device=metric_device)


def select_clip(motion, preprocessed, sim: SimulatedClip, control_hz: float, tau_m: float, metrics_before: dict,
                metric_device: str = "cpu"):
    """Imitation selection of one clip: a ``RefinedClip`` (refined motion, MPJPE, accepted, metrics).

    Args:
        motion: the input clip as given (its metrics are ``metrics_before``).
        preprocessed: the input after preprocessing (what was simulated and what MPJPE compares to).
        sim: its simulation.
        control_hz: the policy rate of ``sim``.
        tau_m: accept when MPJPE (over the refined frames) is below this, metres, and the simulation
            did not fail.
        metric_device: Warp device of the MPJPE and metric kernels.
    """
    from morph_warp.metrics import mpjpe_mm
    from morph_warp.motion.formats.refined import RefinedClip

    refined, body_q, fk = refined_motion(sim, control_hz, motion.fps, motion.frame_count, motion.name, motion.condition)
    t = refined.frame_count
    error = mpjpe_mm(preprocessed.joints[:t], refined.joints, device=metric_device)
    accepted = (not sim.failed) and error < 1000.0 * tau_m
    metrics_refined = _metrics_or_none(refined, metric_device, fk)
    return RefinedClip(
        name=motion.name, condition=motion.condition, fps=motion.fps, input_joints=motion.joints,
        refined_joints=refined.joints, refined_body_q=body_q, refined_rotations=refined.rotations,
        refined_root_translation=refined.root_translation, mpjpe_mm=error, accepted=accepted, failed=sim.failed,
        simulated_frames=sim.body_q.shape[0], metrics_before=metrics_before,
        metrics_after=metrics_refined if accepted else metrics_before, metrics_refined=metrics_refined,
        source=preprocessed.source,
    )


def refine_motions(motions, policy, device="cpu", batch: int | None = None, tau_m: float = DEFAULT_TAU_M, seed: int = 0,
                   record: bool = False, progress=None, world_count: int | None = None,
                   chunk_s: float | None = DEFAULT_CHUNK_S, chunk_overlap_s: float = DEFAULT_OVERLAP_S,
                   warn=None, workers: int | None = None, prebuild_worlds: bool | None = None, extra_moves=None,
                   pool=None, metrics_before=None) -> RefineResult:
    """Refine clips with a policy (the module docstring describes the steps).

    Args:
        motions: input ``Motion`` clips (Z-up metres, at least 4 frames each).
        policy: a ``pipeline.policy.Policy`` (on the torch device matching ``device``).
        device: simulation device.
        batch: parallel worlds per batch; None: the device's default (:func:`default_batch`, as the CLI's).
        tau_m: imitation-selection threshold, metres (0 keeps every input).
        seed: seeds torch and the env's random stream.
        record: keep per-frame reward terms and env MPJPE in ``RefineResult.simulated`` (for rerun).
        progress: optional ``fn(stage, count)``: ``count`` more clips are through stage "prepare"
            (preprocessed, reference arrays; the input metrics follow in the worker processes during the
            simulation, or in this process before selection), "simulate" (simulation finished; with chunks, in
            proportion of the chunks done) or "select" (refined motion resampled, MPJPE, selection, metrics).
        world_count: worlds of the simulation env (see :func:`simulate`; default min(batch, clips
            and chunks, in every placement of ``extra_moves``)); a shard passes the unsharded run's.
        chunk_s: clips longer than this (seconds) are simulated in chunks of this length
            (``pipeline.chunks``); None or 0: never.
        chunk_overlap_s: overlap of consecutive chunks, seconds (at most half a chunk).
        warn: ``fn(line)`` told when the worlds are halved after an out-of-memory error (default: stderr).
        workers: processes for the per-clip host stages (preprocess and input metrics; selection and
            output metrics), ``pipeline.clip_workers``; None: on CPU one per batch of ``batch`` clips up to
            the CPUs (at most 8) when there are two batches or more and 300 s of motion or more, else 1
            below 256 clips, else up to 8 CPUs. On CPU they also simulate the batches (of ``batch``
            worlds) in parallel, one env per batch, with the results of a single process (:func:`simulate`).
        prebuild_worlds: build the env's humanoid worlds (:func:`simulation_humanoid_worlds`, for the world count
            the inputs' durations give, ``chunks.unit_count``) in this process while the worker processes start and
            prepare the clips (without workers, before the clips are prepared); the results are those of a run
            without it. Not on CPU where the worker processes simulate the batches. Meant for CUDA, where this process only waits for
            the workers then. ``timings["prebuild_s"]`` is the build's seconds (inside ``prepare_s``),
            ``stats["prebuilt_worlds"]`` their count (0: not prebuilt). A failed prebuild is dropped and the env
            built as usual. None (the default): on CUDA devices only (an H100, 1,000 clips: the whole call 1.2-3.3 s
            faster in three pairs of calls, benchmarks/RESULTS.md; on CPU the worker processes simulate the batches
            in envs of their own, or nothing overlaps the build).
        extra_moves: optional list (one per clip) of K ``pipeline.retry.FloorMove``: every clip is also simulated
            in K moved placements, in the same batches as the clips themselves (the prepared reference moved,
            ``retry.moved_reference_arrays``), and the first accepted placement is kept, moved back
            (``retry.select_first_accepted``); ``pipeline.retry``'s parallel tries. ``stats`` then also has
            ``placement_verdicts`` (per clip, per placement: (accepted, MPJPE mm), None where not selected) and
            ``simulated_motion_s`` (every placement's simulated seconds).
        pool: optional ``clip_workers.ClipPool`` (entered) for the host stages, instead of one of ``workers``
            processes started for this call (:func:`clip_pool`); the caller keeps it open, so further calls (the
            sequential retries) do not start processes again.
        metrics_before: optional input metrics of the clips (one ``metrics.motion_metrics`` dict per clip), known
            already (a retry's clips are moved copies of clips whose metrics the first pass computed, and the
            metrics do not change with the move): not computed again.

    Returns:
        A :class:`RefineResult`.

    Raises:
        InputError: a clip the reference cannot use (shorter than 2 frames at the policy rate), bad
            chunk settings, or a policy that does not fit the humanoid.
    """
    import torch

    from morph_warp.metrics import metric_device
    from morph_warp.pipeline import batching, chunks
    from morph_warp.sim.reference import join_clips

    motions = list(motions)
    batch = check_refine_arguments(motions, policy, device, batch, tau_m, chunk_s, chunk_overlap_s)
    report = progress or (lambda stage, count: None)
    control_hz = float(policy.env_config.control_hz)
    chunk, overlap = chunks.chunk_frames(chunk_s, chunk_overlap_s, control_hz)
    torch.manual_seed(int(seed))
    metrics_on = metric_device(device)
    if metrics_before is not None and len(metrics_before) != len(motions):
        raise ValueError(f"metrics_before has {len(metrics_before)} entries for {len(motions)} clips")
    if pool is not None and not pool.started:
        raise ValueError("the given ClipPool has worker processes but was not entered (use it as a context manager)")
    own_pool = clip_pool(motions, workers, device, batch) if pool is None else contextlib.nullcontext(pool)
    placements = 1 + (len(extra_moves[0]) if extra_moves else 0)
    if prebuild_worlds is None:
        prebuild_worlds = str(device).startswith("cuda")
    prebuilt_n = None
    if prebuild_worlds:
        # the world count simulate will use, from the units the inputs' durations give (before they are prepared;
        # should the prepared units differ, the env sees another count and builds its own worlds)
        units_expected = chunks.unit_count(motions, control_hz, chunk_s, chunk_overlap_s) * placements
        prebuilt_n = simulation_worlds(int(batch), units_expected, world_count)
    with own_pool as pool:
        if prebuilt_n is not None and _pool_simulates(pool, device, batch, prebuilt_n, units_expected):
            prebuilt_n = None  # the worker processes simulate the batches in envs of their own (simulate)
        t0 = time.perf_counter()
        pending_prepare = pool.submit(prepare_reference, [(m, policy.max_tilt_deg, control_hz) for m in motions])
        # built here while the worker processes start and prepare the clips (with none, before they are prepared)
        tb = time.perf_counter()
        prebuilt = [None if prebuilt_n is None else _prebuilt(policy, device, prebuilt_n)]
        prebuild_s = time.perf_counter() - tb
        done = pending_prepare.result(lambda: report("prepare", 1))
        prepare_compute_s = pending_prepare.compute_s
        prepared, parts = ([d[i] for d in done] for i in range(2))
        # needed only for selection: with worker processes they compute while this process simulates. Submitted once
        # the env is built (simulate's on_env_built): sending the clips to the workers competes for this process's
        # interpreter, and the env build is Python (benchmarks/RESULTS.md)
        pending_before = []

        def submit_input_metrics() -> None:
            if not pending_before:
                pending_before.append(None if metrics_before is not None
                                      else pool.submit(input_metrics, [(m, metrics_on) for m in motions]))
        names = [p.name for p in prepared]
        if extra_moves is not None:
            from morph_warp.pipeline import retry

            parts, names = retry.placed_parts(parts, names, extra_moves)
        try:
            reference = join_clips(parts, names, control_hz)
        except ValueError as err:
            raise InputError(None, str(err)) from None
        units = chunks.plan_units(reference.clip_length, chunk, overlap)
        split = chunks.is_split(units, reference.clip_count)
        sim_reference = chunks.split_reference(reference, units) if split else reference
        t1 = time.perf_counter()
        # the prebuilt worlds are held only in this list, which the first simulation attempt empties, so an
        # out-of-memory retry can free them
        prebuilt_count = 0 if prebuilt[0] is None else prebuilt[0].world_count
        simulated, sim_info, worlds, retries = _simulate_with_fallback(
            sim_reference, policy, device, batch, seed, record, world_count, len(motions),
            lambda count: report("simulate", count), warn or batching.warn_stderr, pool=pool, prebuilt=prebuilt,
            on_env_built=submit_input_metrics)
        submit_input_metrics()  # if simulate did not call it
        if split:
            simulated = chunks.stitch_all(simulated, units, reference)
        overflow = int(sim_info.get("overflow_world_steps", 0))
        if overflow:
            (warn or batching.warn_stderr)(f"warning: the solver's per-world constraint capacity overflowed in {overflow:,} "
                                           "world-steps; those steps dropped contacts or constraints")
        t2 = time.perf_counter()
        before = list(metrics_before) if pending_before[0] is None else pending_before[0].result()
        t2b = time.perf_counter()
        if extra_moves is None:
            clips, select_compute_s = pool.timed_map(
                select_clip, [(m, pre, sim, control_hz, tau_m, mb, metrics_on) for m, pre, sim, mb in zip(motions, prepared, simulated, before)],
                lambda: report("select", 1))
        else:
            n = len(motions)
            placed = [simulated[i::n] for i in range(n)]  # clip i's placements: i, n + i, 2 n + i, ...
            simulated_s = float(sum(s.body_q.shape[0] for s in simulated)) / control_hz
            chosen, select_compute_s = pool.timed_map(
                retry.select_first_accepted,
                [(m, pre, sims, moves, control_hz, tau_m, mb, metrics_on)
                 for m, pre, sims, moves, mb in zip(motions, prepared, placed, extra_moves, before)],
                lambda: report("select", 1))
            clips, simulated, verdicts = ([c[i] for c in chosen] for i in range(3))
    t3 = time.perf_counter()
    timings = {"prepare_s": t1 - t0, "prebuild_s": prebuild_s if prebuilt_n is not None else 0.0,
               "env_build_s": sim_info["env_build_s"],
               "simulate_s": sim_info["simulate_s"],
               "input_metrics_wait_s": t2b - t2, "metrics_s": t3 - t2b, "total_s": t3 - t0,
               # the per-clip work of the host stages, summed over clips: beside the wall times above (and the
               # worker count) it separates the work from the pool's overhead (pickling, transfer, waiting)
               "prepare_compute_s": prepare_compute_s,
               "input_metrics_compute_s": 0.0 if pending_before[0] is None else pending_before[0].compute_s,
               "metrics_compute_s": select_compute_s}
    chunked = len({u.clip % len(motions) for u in units if u.length < reference.clip_length[u.clip]})  # placements: one clip
    stats = {"worlds": worlds, "units": len(units), "chunked_clips": chunked, "workers": pool.workers,
             "prebuilt_worlds": prebuilt_count,
             "overflow_world_steps": overflow,
             "trajectory_frames": sim_info["trajectory_frames"], "oom_retries": retries,
             "simulate_parts": dict(sim_info.get("simulate_parts", {}))}
    if extra_moves is not None:
        stats.update(placement_verdicts=verdicts, simulated_motion_s=simulated_s)
    return RefineResult(clips=clips, inputs=motions, simulated=simulated, tau_m=float(tau_m), control_hz=control_hz,
                        timings=timings, stats=stats,
                        settings=run_settings(policy, device, batch, seed, tau_m, worlds, chunk_s, chunk_overlap_s))


def clip_pool(motions, workers: int | None, device, batch: int | None):
    """A ``clip_workers.ClipPool`` (not yet entered) for refining ``motions``: ``workers`` processes, or, with None,
    ``clip_workers.auto_workers``' choice for their count and total duration on ``device`` with ``batch`` worlds
    (None: the device's default batch). InputError for a bad ``workers``."""
    from morph_warp.pipeline import clip_workers

    batch = default_batch(device) if batch is None else batch
    motion_s = sum(m.frame_count / m.fps for m in motions)
    try:
        procs = clip_workers.auto_workers(len(motions), workers, device=str(device), batch=int(batch), motion_s=motion_s)
    except ValueError as err:
        raise InputError("--workers", str(err)) from None
    return clip_workers.ClipPool(procs)


def check_refine_arguments(motions, policy, device, batch: int | None, tau_m: float, chunk_s, chunk_overlap_s) -> int:
    """InputError for what :func:`refine_motions` cannot refine (no clips, a bad ``tau_m``, ``batch`` or chunking),
    in that order; returns the batch (None: the device's default)."""
    from morph_warp.pipeline import chunks

    if not list(motions):
        raise InputError(None, "no clips to refine")
    if not (math.isfinite(tau_m) and tau_m >= 0):
        raise InputError("--tau", f"must be a number >= 0, got {tau_m}")
    batch = default_batch(device) if batch is None else batch
    if int(batch) < 1:
        raise InputError("--batch", f"must be >= 1, got {batch}")
    chunks.chunk_frames(chunk_s, chunk_overlap_s, float(policy.env_config.control_hz))
    return batch


def _prebuilt(policy, device, worlds: int):
    """:func:`simulation_humanoid_worlds`, or None when building them failed (the env then builds its own)."""
    try:
        return simulation_humanoid_worlds(policy, device, worlds)
    except Exception:  # noqa: BLE001 - e.g. out of memory: simulate builds (and halves) as without a prebuild
        return None


def _simulate_with_fallback(reference, policy, device, batch, seed, record, world_count, clip_count, progress, warn,
                            simulate_fn=None, pool=None, prebuilt=None, on_env_built=None):
    """:func:`simulate` of every unit of ``reference``, halving the worlds after an out-of-memory error.

    ``progress(count)`` hears clips (``clip_count`` in all; units are counted in proportion), never
    more than once for the same work when an attempt is repeated. ``simulate_fn`` replaces
    :func:`simulate` (same signature; tests give it a memory limit). ``pool``: see :func:`simulate`.
    ``prebuilt``: optional one-element list holding prebuilt humanoid worlds (or None) for the first attempt,
    which takes them out of it (a retry after an out-of-memory error builds its own, and the first's can be freed).
    ``on_env_built``: see :func:`simulate` (given to every attempt; the caller's function should act once).

    Returns:
        (SimulatedClips per unit, simulate's info dict, the worlds that ran, how many retries).
    """
    from morph_warp.pipeline import batching

    units = reference.clip_count
    first = simulation_worlds(batch, units, world_count)
    done = {"best": 0, "reported": 0}
    prebuilt = prebuilt if prebuilt is not None else []

    def attempt(n: int):
        count = [0]

        def on_units(newly: int) -> None:
            count[0] += newly
            if count[0] > done["best"]:
                done["best"] = count[0]
                clips = done["best"] * clip_count // units
                if clips > done["reported"]:
                    progress(clips - done["reported"])
                    done["reported"] = clips

        # n worlds: the same env and batches as a run with batch n (a shard's env size shrinks likewise)
        # popped, not read: a retry builds smaller worlds, and the first attempt's must not stay referenced here
        humanoid_worlds = prebuilt.pop() if prebuilt else None
        return (simulate_fn or simulate)(reference, policy, device=device, batch=min(int(batch), n), seed=seed,
                                         record=record, progress=on_units, world_count=None if world_count is None else n,
                                         pool=pool, humanoid_worlds=humanoid_worlds, on_env_built=on_env_built)

    retries = [0]

    def counted_warn(line: str) -> None:
        retries[0] += 1
        warn(line)

    (results, info), worlds = batching.shrink_on_oom(attempt, first, warn=counted_warn)
    return results, info, worlds, retries[0]


def run_settings(policy, device, batch: int, seed: int, tau_m: float, worlds: int | None = None,
                 chunk_s: float | None = DEFAULT_CHUNK_S, chunk_overlap_s: float = DEFAULT_OVERLAP_S) -> dict:
    """The run settings a refine output records in its metadata (``RefineResult.settings``).

    ``worlds`` is the env's world count that ran (smaller than the batch after an out-of-memory
    retry); ``chunk_s`` None (or 0) is recorded as None: no chunking.
    """
    return {"checkpoint": str(policy.path), "checkpoint_iteration": policy.iteration, "device": str(device),
            "batch": int(batch), "worlds": None if worlds is None else int(worlds), "seed": int(seed), "tau_m": float(tau_m),
            "chunk_s": float(chunk_s) if chunk_s else None, "chunk_overlap_s": float(chunk_overlap_s) if chunk_s else None,
            "control_hz": float(policy.env_config.control_hz), "max_tilt_deg": policy.max_tilt_deg}
