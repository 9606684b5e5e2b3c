"""Chunked simulation of long clips: split at the policy rate, simulate the chunks as worlds of their own, stitch.

Why: ``refine`` holds every simulated frame of a batch on the device (``(frames, worlds, 24, 7)``
float32 body transforms, 672 bytes a frame and world), so one long clip in a batch of many worlds
sized the buffer by that clip's length, and a 30-minute clip ran as one world for 54,000 steps.
Cut into chunks, a long clip runs as many parallel worlds and the buffer holds at most
``worlds x chunk`` frames, whatever the clip's length.

Plan (:func:`plan_units`), all in frames at the policy rate: a clip of L frames with L > C (C =
``round(chunk_s * hz)``) is cut into chunks of C frames that overlap by O = ``round(overlap_s * hz)``
frames: chunk i covers [i (C - O), i (C - O) + C); the last one ends at L (it is at least O + 1
frames long). 2 O <= C, so only neighbouring chunks overlap. A clip of at most C frames is one
unit as it is (and when no clip is cut, refine runs exactly as without chunking).

Each chunk becomes a clip of its own in the reference library (:func:`split_reference`): its
frames are sliced from the whole clip's reference, so the reference state it starts from (pose,
and velocities by central differences) is the one the whole clip has at that frame. It is
simulated like any clip: from the reference state at its first frame, with the policy's mean action.

Stitching (:func:`stitch`), per body and frame: outside the overlaps a frame comes from its one
chunk; in the overlap of chunks i and i + 1 (O frames, j = 0..O-1) the output goes from chunk i to
chunk i + 1 with the weight w_j = (j + 1) / (O + 1) of the later chunk: body origins
(1 - w) p_i + w p_{i+1}, body orientations slerp(q_i, q_{i+1}, w) (``motion.quat.slerp``). Refine
builds its output from these body transforms (local rotations from the orientations, the root
translation from body 0), so the blend is the same one refine's resampling uses (positions linear,
rotations slerp). Recorded reward terms and env MPJPE are blended linearly (they are only drawn).

Failure: a chunk whose world terminated after k frames is valid on [start, start + k); the stitched
clip keeps the frames before the first invalid frame of any of its chunks, and is failed (refine
never accepts it), as a whole clip whose world terminated keeps the frames before that step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from morph_warp.errors import InputError

DEFAULT_CHUNK_S = 20.0
DEFAULT_OVERLAP_S = 2.0


@dataclass(frozen=True)
class Unit:
    """One simulated world's clip: frames [start, stop) (policy rate) of input clip ``clip``."""

    clip: int
    start: int
    stop: int

    @property
    def length(self) -> int:
        return self.stop - self.start


def chunk_frames(chunk_s: float | None, overlap_s: float, hz: float) -> tuple[int | None, int]:
    """(C, O): chunk length and overlap in frames at ``hz``; C is None when ``chunk_s`` is None or 0 (no chunking).

    Raises:
        InputError: (naming ``--chunk-seconds`` / ``--chunk-overlap-seconds``) a negative or
            non-finite value, a chunk under 2 frames, or an overlap above half a chunk.
    """
    if chunk_s is None or chunk_s == 0:
        return None, 0
    if not (math.isfinite(chunk_s) and chunk_s > 0):
        raise InputError("--chunk-seconds", f"must be a number > 0 (0: no chunking), got {chunk_s}")
    if not (math.isfinite(overlap_s) and overlap_s >= 0):
        raise InputError("--chunk-overlap-seconds", f"must be a number >= 0, got {overlap_s}")
    c, o = int(round(chunk_s * hz)), int(round(overlap_s * hz))
    if c < 2:
        raise InputError("--chunk-seconds", f"{chunk_s} s is {c} frames at {hz:g} Hz; a chunk needs at least 2")
    if 2 * o > c:
        raise InputError("--chunk-overlap-seconds", f"{overlap_s} s ({o} frames) is more than half of a "
                                                    f"{chunk_s} s chunk ({c} frames)")
    return c, o


def clip_spans(length: int, chunk: int | None, overlap: int) -> list[tuple[int, int]]:
    """[(start, stop)] frames of the chunks of a clip of ``length`` frames (one span when it is not cut)."""
    if chunk is None or length <= chunk:
        return [(0, int(length))]
    stride = chunk - overlap
    spans, start = [], 0
    while start + chunk < length:
        spans.append((start, start + chunk))
        start += stride
    spans.append((start, int(length)))
    return spans


def plan_units(lengths, chunk: int | None, overlap: int) -> list[Unit]:
    """The simulated units of clips of ``lengths`` frames (policy rate), in clip order, chunks in time order."""
    return [Unit(k, a, b) for k, n in enumerate(lengths) for a, b in clip_spans(int(n), chunk, overlap)]


def is_split(units, clip_count: int) -> bool:
    """Whether any clip was cut (more units than clips)."""
    return len(units) != clip_count


def policy_frames(motion, hz: float) -> int:
    """Frames of ``motion`` at the policy rate ``hz`` as ``sim.reference.prepare_clip`` resamples it."""
    if abs(motion.fps - hz) <= 1e-6:
        return int(motion.frame_count)
    return max(1, int(round(motion.frame_count * float(hz) / motion.fps)))


def unit_count(motions, hz: float, chunk_s: float | None, overlap_s: float) -> int:
    """Units (simulated worlds' clips) of ``motions`` under the chunking: what sizes the unsharded env."""
    c, o = chunk_frames(chunk_s, overlap_s, hz)
    return sum(len(clip_spans(policy_frames(m, hz), c, o)) for m in motions)


def split_reference(reference, units):
    """A ``ReferenceClips`` with one clip per unit: its frames sliced from its clip in ``reference``."""
    from morph_warp.sim.reference import slice_clips

    return slice_clips(reference, [(u.clip, u.start, u.stop) for u in units],
                       [f"{reference.names[u.clip]}@{u.start}" for u in units])


def blend_weights(overlap: int) -> np.ndarray:
    """(O,) float64 weights of the later chunk over an overlap of O frames: (j + 1) / (O + 1)."""
    return np.arange(1, overlap + 1, dtype=np.float64) / (overlap + 1)


def _blend_body_q(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    from morph_warp.motion import quat

    wb = w[:, None, None]
    pos = (1.0 - wb) * a[..., :3].astype(np.float64) + wb * b[..., :3].astype(np.float64)
    rot = quat.slerp(a[..., 3:7].astype(np.float64), b[..., 3:7].astype(np.float64), np.broadcast_to(w[:, None], a.shape[:2]))
    return np.concatenate([pos, rot], -1).astype(np.float32)


def _blend_linear(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    wb = w.reshape((-1,) + (1,) * (a.ndim - 1))
    return ((1.0 - wb) * a.astype(np.float64) + wb * b.astype(np.float64)).astype(np.float32)


def _stitch_array(parts, spans, length: int, blend) -> np.ndarray:
    """One (length, ...) array from per-chunk arrays ``parts`` covering ``spans`` (each long enough)."""
    out = np.empty((length,) + parts[0].shape[1:], parts[0].dtype)
    prev_stop = 0
    for part, (start, stop) in zip(parts, spans):
        lo, hi = min(start, length), min(stop, length)
        if hi <= lo:
            break
        shared = max(0, min(prev_stop, hi) - lo)  # frames also covered by the previous chunk
        if shared:
            w = blend_weights(prev_stop - start)[:shared]
            out[lo:lo + shared] = blend(out[lo:lo + shared], part[:shared], w)
        out[lo + shared:hi] = part[shared:hi - start]
        prev_stop = stop
    return out


def stitch(sims, units, reference_pos: np.ndarray):
    """One ``pipeline.refine.SimulatedClip`` of a whole clip from its chunks' simulations (module docstring).

    Args:
        sims: the SimulatedClips of the clip's units, in time order.
        units: the matching :class:`Unit` s (one clip, consecutive chunks).
        reference_pos: (L, 24, 3) the whole clip's reference body origins at the policy rate.
    """
    from morph_warp.pipeline.refine import SimulatedClip

    if len(sims) == 1 and units[0].start == 0:
        return sims[0]
    spans = [(u.start, u.stop) for u in units]
    # the first frame of a failed chunk past its last valid one: the clip is cut there
    failed_at = [u.start + s.body_q.shape[0] for u, s in zip(units, sims) if s.failed]
    failed = bool(failed_at)
    length = min(failed_at + [units[-1].stop])
    body_q = _stitch_array([s.body_q for s in sims], spans, length, _blend_body_q)
    terms = mpjpe = None
    if all(s.terms is not None for s in sims):
        terms = _stitch_array([s.terms for s in sims], spans, length, _blend_linear)
        mpjpe = _stitch_array([s.mpjpe_m for s in sims], spans, length, _blend_linear)
    return SimulatedClip(body_q=body_q, failed=failed, reference_pos=reference_pos, terms=terms, mpjpe_m=mpjpe)


def stitch_all(unit_sims, units, reference) -> list:
    """One SimulatedClip per clip of ``reference`` (the unsplit library) from the units' simulations."""
    out = []
    k = 0
    for c in range(reference.clip_count):
        j = k
        while j < len(units) and units[j].clip == c:
            j += 1
        if j - k == 1:
            out.append(unit_sims[k])
        else:
            start, length = int(reference.clip_start[c]), int(reference.clip_length[c])
            out.append(stitch(unit_sims[k:j], units[k:j], reference.body_pos[start:start + length].copy()))
        k = j
    return out
