"""Reference motions prepared for imitation: resampled to the control rate, retargeted, differentiated.

numpy only; ``sim.motion_library`` uploads the result to a Warp device.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from morph_warp.motion import quat
from morph_warp.motion.kinematics import forward_kinematics, inverse_kinematics
from morph_warp.motion.motion import Motion
from morph_warp.motion.resample import resample
from morph_warp.motion.joint_coords import default_hinge_limits, local_rotations_to_joint_q, wrap_angle


@dataclass
class ReferenceClips:
    """All clips concatenated along frames (F = sum of clip lengths), at ``fps``.

    Attributes:
        body_pos: (F, 24, 3) float32 body origin positions (FK of the retargeted skeleton), world Z-up m.
        body_rot: (F, 24, 4) float32 body orientations (x, y, z, w), world.
        body_vel: (F, 24, 3) float32 body origin linear velocities, m/s (central differences).
        body_angvel: (F, 24, 3) float32 body angular velocities, rad/s, world frame.
        joint_q: (F, 76) float32 Newton joint coordinates (free root 7 + 69 hinge angles, radians).
        joint_qd: (F, 75) float32 joint velocities: root origin linear velocity (m/s, world; Newton wants the COM velocity, the env converts), root angular velocity (rad/s, world), 69 hinge rates (rad/s).
        clip_start: (C,) int32 first frame of each clip in the concatenation.
        clip_length: (C,) int32 frames of each clip (>= 2).
        fps: control rate (Hz).
        names: clip names.
    """

    body_pos: np.ndarray
    body_rot: np.ndarray
    body_vel: np.ndarray
    body_angvel: np.ndarray
    joint_q: np.ndarray
    joint_qd: np.ndarray
    clip_start: np.ndarray
    clip_length: np.ndarray
    fps: float
    names: tuple

    @property
    def clip_count(self) -> int:
        return int(self.clip_start.shape[0])

    @property
    def frame_count(self) -> int:
        return int(self.body_pos.shape[0])


def _angular_velocity(rot: np.ndarray, fps: float) -> np.ndarray:
    """World angular velocity (T, J, 3) from orientations (T, J, 4) by central differences."""
    if rot.shape[0] < 2:
        return np.zeros(rot.shape[:-1] + (3,))
    nxt = np.concatenate([rot[1:], rot[-1:]], 0)
    prv = np.concatenate([rot[:1], rot[:-1]], 0)
    steps = np.full((rot.shape[0], 1, 1), 2.0)
    steps[0] = steps[-1] = 1.0
    return quat.to_axis_angle(quat.multiply(nxt, quat.conjugate(prv))) * fps / steps


def _angle_rate(angles: np.ndarray, fps: float) -> np.ndarray:
    """Rates (T, K) of angles (T, K) by central differences of the wrapped steps (a crossing of +-pi is not a jump)."""
    if angles.shape[0] < 2:
        return np.zeros_like(angles)
    step = wrap_angle(np.diff(angles, axis=0))  # (T-1, K) from frame t to t+1
    rate = np.empty_like(angles)
    rate[0], rate[-1] = step[0], step[-1]
    rate[1:-1] = 0.5 * (step[:-1] + step[1:])
    return rate * fps


def _derivative(x: np.ndarray, fps: float) -> np.ndarray:
    return np.gradient(x, axis=0) * fps if x.shape[0] > 1 else np.zeros_like(x)


def prepare_clip(motion: Motion, fps: float) -> dict:
    """Arrays of one clip at ``fps`` (see ``ReferenceClips`` for their meaning)."""
    m = resample(motion, fps) if abs(motion.fps - fps) > 1e-6 else motion
    if m.rotations is None:
        ik = inverse_kinematics(m.joints, m.skeleton)
        rotations, root = ik.rotations.astype(np.float64), ik.root_translation.astype(np.float64)
    else:
        rotations, root = m.rotations.astype(np.float64), m.root_translation.astype(np.float64)
    g, p = forward_kinematics(rotations, root, m.skeleton)
    # hinge angles in [-pi, pi), on the Euler branch that fits the joint limits: the reset state and the PD
    # targets come from them, and angles far outside the limits (unwrapped ones reached 20 rad) make the
    # limit constraints throw the limbs about
    jq = local_rotations_to_joint_q(rotations, root, hinge_limits=default_hinge_limits())
    omega = _angular_velocity(g, fps)
    jqd = np.concatenate([_derivative(p[:, 0], fps), omega[:, 0], _angle_rate(jq[:, 7:], fps)], -1)
    return dict(body_pos=p, body_rot=g, body_vel=_derivative(p, fps), body_angvel=omega, joint_q=jq, joint_qd=jqd)


FRAME_ARRAYS = ("body_pos", "body_rot", "body_vel", "body_angvel", "joint_q", "joint_qd")
"""the per-frame arrays of ``ReferenceClips``"""


def ground_offsets(reference: ReferenceClips, heights: np.ndarray, float_window_s: float = 1.0) -> np.ndarray:
    """(F,) float32 vertical offsets (m) that put every frame of ``reference`` on the floor where it cannot be.

    ``heights`` (F,) is the height (m; negative: below the floor z = 0) of the lowest point of the humanoid's
    collision shapes in each frame (``sim.env.lowest_heights``).

    A frame whose lowest collision point is below the floor is raised by its depth: no motion sinks. A frame is
    lowered only when the humanoid stays in the air for the whole window of ``float_window_s`` centred on it
    (clipped to its clip): by the least height in that window, so that the window's lowest frame touches the
    floor. A jump's flight is shorter than such a window and keeps its height; generated clips that float for
    seconds do not. ``float_window_s`` 0 lowers nothing.
    """
    h = np.asarray(heights, np.float64)
    half = int(round(0.5 * float_window_s * reference.fps))
    out = np.zeros(reference.frame_count, np.float32)
    for s, n in zip(reference.clip_start, reference.clip_length):
        hc = h[s:s + n]
        if float_window_s <= 0:
            lowest_near = np.zeros_like(hc)  # lowers nothing
        else:
            padded = np.pad(hc, half, mode="edge")
            lowest_near = np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1).min(axis=-1)
        out[s:s + n] = np.where(hc < 0.0, -hc, -np.maximum(lowest_near, 0.0))
    return out


def shifted_vertically(reference: ReferenceClips, offsets: np.ndarray) -> ReferenceClips:
    """``reference`` with frame f raised by ``offsets[f]`` metres (F,): body and root heights, and the vertical
    velocities by the offsets' rate (central differences within each clip, as every velocity here)."""
    offsets = np.asarray(offsets, np.float64)
    rate = np.zeros_like(offsets)
    for s, n in zip(reference.clip_start, reference.clip_length):
        rate[s:s + n] = _derivative(offsets[s:s + n], reference.fps)
    pos, vel = reference.body_pos.copy(), reference.body_vel.copy()
    q, qd = reference.joint_q.copy(), reference.joint_qd.copy()
    pos[..., 2] += offsets[:, None].astype(pos.dtype)
    vel[..., 2] += rate[:, None].astype(vel.dtype)
    q[:, 2] += offsets.astype(q.dtype)
    qd[:, 2] += rate.astype(qd.dtype)
    return dataclasses.replace(reference, body_pos=pos, body_vel=vel, joint_q=q, joint_qd=qd)


def slice_clips(reference: ReferenceClips, spans, names) -> ReferenceClips:
    """A ``ReferenceClips`` of frames [start, stop) of clip ``clip`` for each (clip, start, stop) in ``spans``,
    in that order, named ``names``."""
    frames = np.concatenate([np.arange(reference.clip_start[c] + a, reference.clip_start[c] + b) for c, a, b in spans])
    lengths = np.array([b - a for _, a, b in spans], np.int32)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int32)
    sliced = {k: np.ascontiguousarray(getattr(reference, k)[frames]) for k in FRAME_ARRAYS}
    return ReferenceClips(**sliced, clip_start=starts, clip_length=lengths, fps=reference.fps, names=tuple(names))


def select_clips(reference: ReferenceClips, ids) -> ReferenceClips:
    """The clips ``ids`` of ``reference`` (whole, in that order, same names)."""
    return slice_clips(reference, [(int(c), 0, int(reference.clip_length[c])) for c in ids],
                       [reference.names[int(c)] for c in ids])


def build_reference(motions: list[Motion], fps: float = 30.0) -> ReferenceClips:
    """Concatenate clips at the control rate. Clips shorter than 2 frames at ``fps`` are refused."""
    return join_clips([prepare_clip(m, fps) for m in motions], [m.name for m in motions], fps)


def join_clips(parts: list[dict], names, fps: float) -> ReferenceClips:
    """``ReferenceClips`` of per-clip :func:`prepare_clip` arrays (so that they can be prepared in parallel).

    Raises:
        ValueError: a clip shorter than 2 frames.
    """
    for part, name in zip(parts, names):
        if part["body_pos"].shape[0] < 2:
            raise ValueError(f"clip {name!r} is shorter than 2 frames at {fps} fps")
    lengths = np.array([p["body_pos"].shape[0] for p in parts], dtype=np.int32)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int32)
    cat = {k: np.concatenate([p[k] for p in parts], 0).astype(np.float32, copy=False) for k in parts[0]}
    return ReferenceClips(**cat, clip_start=starts, clip_length=lengths, fps=float(fps), names=tuple(names))
