"""Second tries for rejected clips: refine them again moved rigidly along the floor, keep a try that is accepted.

Which borderline clips a policy completes is partly rounding: the same clip turned about the vertical and shifted
along the floor is the same task for the physics (the floor is level and unbounded, the policy observes in its
heading frame, preprocessing commutes with the move), yet it passes or fails with other rounding
(``benchmarks/acceptance_spread.py``: 2-3 of the 14 shared clips change verdict between placements). So
``refine_with_retries`` refines the clips imitation selection rejected once more per try, each moved by a
:class:`FloorMove` drawn from the seed, and keeps the first try accepted, moved back exactly into the input's place.
Clips that no try completes keep their first verdict (their input is selected). Every kept result is a real
simulation of the clip; only the rounding that decided it differs.

The tries run after the first pass (``mode="sequential"``, the default: a pass per try over the clips still
rejected) or beside it (``mode="parallel"``: every clip's placements in the first pass's batches,
``refine_motions(extra_moves=)``, the first accepted kept in try order), with the same moves
(:meth:`FloorMove.for_clip`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from morph_warp.errors import InputError
from morph_warp.motion import quat

# tries of a rejected clip when the caller gives none (``morph-warp refine --retries``)
DEFAULT_RETRIES = 1
# how the tries run (``morph-warp refine --retry-mode``): "sequential" refines the rejected clips again after the first
# pass; "parallel" simulates every clip's tries beside it, in its batches. Parallel pays where many clips are rejected
# and every placement fits one batch, and costs where few are (benchmarks/RESULTS.md: the shared clips on CPU 78 -> 60 s,
# the clean walks 39.6 -> 46.8 s), so it is not the default
RETRY_MODES = ("sequential", "parallel")
DEFAULT_RETRY_MODE = "sequential"
# a try's shift along each floor axis is drawn from [-SHIFT_M, SHIFT_M] metres (as acceptance_spread's default)
SHIFT_M = 1.0


@dataclasses.dataclass(frozen=True)
class FloorMove:
    """A turn by ``angle`` radians about the vertical through ``pivot`` (x, y), then a shift by ``shift`` (x, y),
    metres, in our Z-up frame: a point x goes to pivot + R (x - pivot) + shift."""

    angle: float
    pivot: tuple
    shift: tuple

    @staticmethod
    def about_start(motion, angle: float, shift_xy) -> "FloorMove":
        """The move by ``angle`` and ``shift_xy`` (2,) about ``motion``'s first root position (its first joint when
        it has no root translation)."""
        root0 = motion.root_translation[0] if motion.root_translation is not None else motion.joints[0, 0]
        return FloorMove(float(angle), (float(root0[0]), float(root0[1])), (float(shift_xy[0]), float(shift_xy[1])))

    @staticmethod
    def draw(motion, rng: np.random.Generator, shift_m: float = SHIFT_M) -> "FloorMove":
        """A random move of ``motion`` about its start: angle uniform in [-pi, pi), shift uniform in
        [-shift_m, shift_m] on each floor axis."""
        angle = rng.uniform(-np.pi, np.pi)
        return FloorMove.about_start(motion, angle, rng.uniform(-shift_m, shift_m, 2))

    @staticmethod
    def for_clip(motion, seed: int, attempt: int, clip_id: int) -> "FloorMove":
        """Try ``attempt``'s move of the clip ``clip_id`` (its index in the whole input, which a shard keeps):
        :meth:`draw` from a generator seeded with (``seed``, ``attempt``, ``clip_id``), so that a clip's move does not
        depend on which other clips are refined or rejected with it."""
        return FloorMove.draw(motion, np.random.default_rng([int(seed), int(attempt), int(clip_id)]))

    def _turn(self, sign: float) -> np.ndarray:
        return quat.from_axis_angle(np.array([0.0, 0.0, sign * self.angle]))

    def _centre(self) -> np.ndarray:
        return np.array([self.pivot[0], self.pivot[1], 0.0])

    def vectors(self, v: np.ndarray, inverse: bool = False) -> np.ndarray:
        """Free vectors (..., 3), e.g. velocities, turned with the move (or back), float64: no pivot, no shift."""
        return quat.rotate(self._turn(-1.0 if inverse else 1.0), np.asarray(v, np.float64))

    def points(self, x: np.ndarray, inverse: bool = False) -> np.ndarray:
        """Points (..., 3) moved (or, ``inverse``, moved back), float64."""
        x = np.asarray(x, np.float64)
        centre, shift = self._centre(), np.array([self.shift[0], self.shift[1], 0.0])
        if inverse:
            return centre + self.vectors(x - centre - shift, inverse=True)
        return centre + self.vectors(x - centre) + shift

    def orientations(self, q: np.ndarray, inverse: bool = False) -> np.ndarray:
        """World orientations (..., 4) xyzw turned with the move (or back), float64."""
        q = np.asarray(q, np.float64)
        turn = np.broadcast_to(self._turn(-1.0 if inverse else 1.0), q.shape)
        return quat.multiply(turn, q)

    def motion(self, motion):
        """``motion`` moved: joints and root translation as points, the root's rotation turned."""
        rotations = None
        if motion.rotations is not None:
            rotations = motion.rotations.astype(np.float64).copy()
            rotations[:, 0] = self.orientations(rotations[:, 0])
        root = None if motion.root_translation is None else self.points(motion.root_translation)
        return motion.copy(joints=self.points(motion.joints), rotations=rotations, root_translation=root)

    def body_q(self, body_q: np.ndarray, inverse: bool = False) -> np.ndarray:
        """Body transforms (..., 7) (px, py, pz, qx, qy, qz, qw) moved (or back), float32."""
        out = np.empty(np.shape(body_q), np.float32)
        out[..., :3] = self.points(body_q[..., :3], inverse)
        out[..., 3:] = self.orientations(body_q[..., 3:], inverse)
        return out


def moved_reference_arrays(parts: dict, move: FloorMove) -> dict:
    """``sim.reference.prepare_clip`` arrays of a clip, moved rigidly by ``move`` (float32, as refine keeps them):
    body origins and the root's position as points; body orientations and the root's as orientations; world linear
    and angular velocities turned; hinge angles and rates as they are (the move does not change the pose)."""
    q, qd = np.array(parts["joint_q"], np.float64), np.array(parts["joint_qd"], np.float64)
    q[:, :3], q[:, 3:7] = move.points(q[:, :3]), move.orientations(q[:, 3:7])
    qd[:, :3], qd[:, 3:6] = move.vectors(qd[:, :3]), move.vectors(qd[:, 3:6])
    out = {"body_pos": move.points(parts["body_pos"]), "body_rot": move.orientations(parts["body_rot"]),
           "body_vel": move.vectors(parts["body_vel"]), "body_angvel": move.vectors(parts["body_angvel"]),
           "joint_q": q, "joint_qd": qd}
    return {k: np.asarray(v, np.float32) for k, v in out.items()}


def placed_parts(parts: list, names: list, extra_moves: list) -> tuple[list, list]:
    """Reference arrays and names of every clip and then of its moved placements, placement by placement: clip i's
    placement a (1..K) is entry a n + i (n clips; ``extra_moves[i][a - 1]`` its move, K the same for every clip)."""
    k = {len(m) for m in extra_moves}
    if len(extra_moves) != len(parts) or len(k) != 1:
        raise ValueError("extra_moves must hold the same number of moves for every clip")
    k = k.pop()
    moved = [moved_reference_arrays(parts[i], extra_moves[i][a]) for a in range(k) for i in range(len(parts))]
    return list(parts) + moved, list(names) + [f"{names[i]}#try{a + 1}" for a in range(k) for i in range(len(parts))]


def select_first_accepted(motion, preprocessed, sims, moves, control_hz: float, tau_m: float, metrics_before: dict,
                          metric_device: str = "cpu"):
    """Imitation selection over a clip's placements (``refine.select_clip`` of each, in order, until one is
    accepted): ``sims`` its simulations, the first as given, the others moved by ``moves`` (one per further
    placement). Returns (RefinedClip, SimulatedClip) of the first accepted placement, moved back (or of the first
    placement when none is), and the verdicts: per placement (accepted, MPJPE mm), None for those not selected."""
    from morph_warp.pipeline.refine import select_clip

    first = select_clip(motion, preprocessed, sims[0], control_hz, tau_m, metrics_before, metric_device)
    verdicts = [(first.accepted, first.mpjpe_mm)] + [None] * len(moves)
    if first.accepted or not tau_m > 0:
        return first, sims[0], verdicts
    for attempt, (move, sim) in enumerate(zip(moves, sims[1:]), start=1):
        # the input as given serves for its rate, name and condition; _moved_back keeps the first's input joints
        clip = select_clip(motion, move.motion(preprocessed), sim, control_hz, tau_m, metrics_before, metric_device)
        verdicts[attempt] = (clip.accepted, clip.mpjpe_mm)
        if clip.accepted:
            back, sim_back = _moved_back(clip, sim, first, move, attempt)
            return back, sim_back, verdicts
    return first, sims[0], verdicts


def _moved_back(clip, sim, first, move: FloorMove, attempt: int):
    """(RefinedClip, SimulatedClip) of a try, moved back into the input's place; ``first`` is the clip's first
    RefinedClip, whose input joints, metrics of the input and source it keeps (the metrics are invariant to the
    move; these are the input's own, not the moved copy's). MPJPE and the metrics of the refined motion are
    invariant too."""
    rotations = clip.refined_rotations.astype(np.float64)
    rotations[:, 0] = move.orientations(rotations[:, 0], inverse=True)
    source = dict(first.source, retry={"attempt": attempt, "angle_rad": move.angle, "pivot_m": list(move.pivot),
                                       "shift_m": list(move.shift)})
    back = dataclasses.replace(
        clip, input_joints=first.input_joints, refined_joints=move.points(clip.refined_joints, inverse=True),
        refined_body_q=move.body_q(clip.refined_body_q, inverse=True), refined_rotations=rotations,
        refined_root_translation=move.points(clip.refined_root_translation, inverse=True),
        metrics_before=first.metrics_before,
        metrics_after=clip.metrics_refined if clip.accepted else first.metrics_before, source=source)
    sim_back = dataclasses.replace(sim, body_q=move.body_q(sim.body_q, inverse=True),
                                   reference_pos=move.points(sim.reference_pos, inverse=True).astype(np.float32))
    return back, sim_back


def _add_timings(total: dict, more: dict) -> dict:
    """Two dicts of numbers added key by key (a missing key counts 0)."""
    return {k: total.get(k, 0.0) + more.get(k, 0.0) for k in set(total) | set(more)}


def refine_with_retries(motions, policy, retries: int = 0, seed: int = 0, progress=None, on_retry=None,
                        mode: str = DEFAULT_RETRY_MODE, clip_ids=None, **refine_kwargs):
    """``pipeline.refine.refine_motions`` of ``motions``, then up to ``retries`` more tries of the clips it rejected.

    Try ``a`` (1..retries) refines every clip still rejected moved by ``FloorMove.for_clip`` (one draw per clip and
    try, seeded with (``seed``, a, the clip's id: ``clip_ids[i]``, default i; a shard passes the clips' indices in the
    whole input, so their moves are the unsharded run's)), with the same settings; an accepted try replaces the clip's
    result, moved back. With ``tau_m`` 0 no clip is accepted and no try runs. ``progress(stage, count)`` hears the
    first pass's stages, then ``("retry", count)`` as clips of a try finish simulating; ``on_retry(attempt, clips)``
    is told before each try how many clips it refines.

    ``mode`` (:data:`RETRY_MODES`) "parallel" instead simulates every clip's tries in
    the first pass's batches, with the same moves, the prepared reference moved rather than the input prepared
    again, and keeps the first accepted placement in try order: the same selection in one pass (up to the rounding
    that other batches and the moved reference bring). ``on_retry`` is
    not called then, and ``progress`` hears the one pass.

    Returns the ``RefineResult`` with the first pass's inputs and order; ``timings`` and ``stats["simulate_parts"]``
    summed over the passes,
    ``stats["retried_clips"]`` (clips tried per try: rejected by the tries before), ``stats["retry_accepted"]``
    (accepted per try), ``stats["retry_mode"]`` (the mode that ran), ``stats["simulated_motion_s"]`` (seconds of
    motion simulated over every pass or placement, which ``RefineResult.simulated_seconds`` then reports),
    ``settings["retries"]`` and ``settings["retry_mode"]`` (``mode`` as given); with sequential tries also
    ``stats["pass_timings"]``: each pass's own ``timings`` (the first pass's, then each try's) with its ``clips``.
    """
    from morph_warp.pipeline.refine import check_refine_arguments, clip_pool

    retries = check_retries(retries)
    report = progress or (lambda stage, count: None)
    motions = list(motions)
    if "metrics_before" in refine_kwargs:
        raise TypeError("refine_with_retries computes the input metrics itself; metrics_before is for refine_motions")
    ids = list(range(len(motions))) if clip_ids is None else [int(k) for k in clip_ids]
    if len(ids) != len(motions):
        raise ValueError(f"clip_ids has {len(ids)} entries for {len(motions)} clips")
    args = _refine_arguments(motions, policy, refine_kwargs)
    if placements(retries, mode, args["tau_m"]) > 1:
        return _refine_with_parallel_tries(motions, policy, retries, seed, ids, report, refine_kwargs)
    if args["pool"] is not None:
        return _refine_with_sequential_tries(motions, policy, retries, mode, seed, ids, report, on_retry, refine_kwargs)
    # one pool of worker processes for the first pass and every try: a try starts none of its own (on CPU a try of
    # two batches or more then simulates them in these processes too, as the first pass does)
    check_refine_arguments(motions, policy, args["device"], args["batch"], args["tau_m"], args["chunk_s"],
                           args["chunk_overlap_s"])
    with clip_pool(motions, args["workers"], args["device"], args["batch"]) as pool:
        return _refine_with_sequential_tries(motions, policy, retries, mode, seed, ids, report, on_retry,
                                             dict(refine_kwargs, pool=pool))


def _refine_arguments(motions, policy, refine_kwargs) -> dict:
    """``refine_motions``' arguments as a call with ``refine_kwargs`` gets them, its defaults filled in (one place
    holds the defaults). Raises TypeError for a keyword it does not take, as the call would."""
    import inspect

    from morph_warp.pipeline.refine import refine_motions

    bound = inspect.signature(refine_motions).bind(motions, policy, **refine_kwargs)
    bound.apply_defaults()
    return bound.arguments


def _refine_with_sequential_tries(motions, policy, retries: int, mode: str, seed: int, ids, report, on_retry,
                                  refine_kwargs):
    """``refine_with_retries`` with the tries after the first pass, each a pass over the clips still rejected."""
    from morph_warp.pipeline.refine import refine_motions

    result = refine_motions(motions, policy, seed=seed, progress=report, **refine_kwargs)
    tried, gained = [], []
    simulated_s = result.simulated_seconds()
    passes = [dict(result.timings, clips=len(motions))]
    for attempt in range(1, retries + 1):
        rejected = [i for i, c in enumerate(result.clips) if not c.accepted]
        if not rejected or not result.tau_m > 0:
            break
        moves = [FloorMove.for_clip(motions[i], seed, attempt, ids[i]) for i in rejected]
        if on_retry is not None:
            on_retry(attempt, len(rejected))
        # a try's env fits its own clips; the input metrics are the first pass's (_moved_back keeps those anyway)
        again = refine_motions([m.motion(motions[i]) for m, i in zip(moves, rejected)], policy, seed=seed,
                               progress=lambda stage, count: report("retry", count) if stage == "simulate" else None,
                               metrics_before=[result.clips[i].metrics_before for i in rejected],
                               **dict(refine_kwargs, world_count=None))
        kept = 0
        for i, move, clip, sim in zip(rejected, moves, again.clips, again.simulated):
            if clip.accepted:
                result.clips[i], result.simulated[i] = _moved_back(clip, sim, result.clips[i], move, attempt)
                kept += 1
        tried.append(len(rejected))
        gained.append(kept)
        simulated_s += again.simulated_seconds()
        passes.append(dict(again.timings, clips=len(rejected)))
        result.timings = _add_timings(result.timings, again.timings)
        parts = _add_timings(result.stats.get("simulate_parts") or {}, again.stats.get("simulate_parts") or {})
        result.stats = dict(result.stats, simulate_parts=parts)
    result.stats = dict(result.stats, retried_clips=tried, retry_accepted=gained, simulated_motion_s=simulated_s,
                        retry_mode="sequential", pass_timings=passes)
    result.settings = dict(result.settings, **retry_settings(retries, mode))
    return result


def _refine_with_parallel_tries(motions, policy, retries: int, seed: int, ids, report, refine_kwargs):
    """``refine_with_retries`` with every try simulated beside the first pass (``refine_motions(extra_moves=)``)."""
    from morph_warp.pipeline.refine import refine_motions

    moves = [[FloorMove.for_clip(m, seed, a, k) for a in range(1, retries + 1)] for m, k in zip(motions, ids)]
    result = refine_motions(motions, policy, seed=seed, progress=report, extra_moves=moves, **refine_kwargs)
    verdicts = result.stats["placement_verdicts"]
    tried = [sum(1 for v in verdicts if v[a] is not None) for a in range(1, retries + 1)]
    gained = [sum(1 for v in verdicts if v[a] is not None and v[a][0]) for a in range(1, retries + 1)]
    while tried and tried[-1] == 0:  # as the sequential tries, which stop once no clip is left rejected
        tried.pop(), gained.pop()
    result.stats = dict(result.stats, retried_clips=tried, retry_accepted=gained, retry_mode="parallel")
    result.settings = dict(result.settings, **retry_settings(retries, "parallel"))
    return result


def retry_settings(retries: int, mode: str) -> dict:
    """The retry settings a refine output records in its metadata (``RefineResult.settings``; a clip-less shard's
    too, so that ``refine-merge`` finds them equal)."""
    return {"retries": int(retries), "retry_mode": mode}


def placements(retries: int, mode: str, tau_m: float) -> int:
    """Placements simulated per clip in the first pass: 1 + ``retries`` when the tries run in parallel, else 1."""
    return 1 + int(retries) if check_retry_mode(mode) == "parallel" and tau_m > 0 else 1


def check_retry_mode(mode: str) -> str:
    """``mode`` when it is one of :data:`RETRY_MODES`, else InputError for ``--retry-mode``."""
    if mode not in RETRY_MODES:
        raise InputError("--retry-mode", f"must be one of {', '.join(RETRY_MODES)}, got {mode!r}")
    return mode


def retry_summary(result) -> str | None:
    """One report line on the tries, or None when none ran."""
    tried, gained = result.stats.get("retried_clips") or [], result.stats.get("retry_accepted") or []
    if not tried:
        return None
    parts = [f"try {a}: {g} of {t}" for a, (t, g) in enumerate(zip(tried, gained), start=1)]
    return f"retried rejected clips moved along the floor; accepted {sum(gained)} more ({', '.join(parts)})"


def check_retries(retries) -> int:
    """``retries`` as an int >= 0, else InputError for ``--retries``."""
    if isinstance(retries, bool) or not isinstance(retries, (int, np.integer)) or retries < 0:
        raise InputError("--retries", f"must be an integer >= 0, got {retries}")
    return int(retries)
