"""Physical-plausibility metrics of one motion clip, and MPJPE between two clips.

Inputs are world Z-up metres with the floor at z = 0. The body surface is the simulated humanoid's
collision shapes (``morph_warp.motion.body_shapes``: capsules, spheres, boxes) posed by the body
transforms; ``h_t`` is the height of its lowest point at frame t (exact; see
``morph_warp.motion.surface``) and ``eps = 5 mm``. Over a clip of T frames:

- ``penetrate_mm`` = 1000 * mean_t max(0, -h_t).
- ``float_mm`` = 1000 * mean_t max(0, h_t - eps).
- ``skate_mm`` (mm per frame) = 1000 * mean over the T-1 transitions t -> t+1 of s_t, where s_t is
  the mean horizontal displacement |q_{t+1,k}.xy - q_{t,k}.xy| over the foot surface points q_k
  (the lowest points of the 4 foot/toe shapes, ``BodyShapes.foot``) whose height is <= eps in both
  frames t and t+1, and s_t = 0 when no point qualifies. A shape lying flat within 5 mm has its
  lowest point in the middle of the tied face or edge (``morph_warp.motion.surface``), so a flat
  foot's point does not jump between the corners of its sole.
- ``pfc``: EDGE's physical foot contact score (Tseng et al. 2023, ``calc_physical_score``), per
  clip, on the joint positions (not the body surface), z up. With joints x (T, J, 3) and dt = 1/fps: root velocity v_t = (x_{t+1,0} - x_{t,0}) / dt,
  root acceleration a_t = (v_{t+1} - v_t) / dt for t = 0..T-3; its vertical component is clamped
  to >= 0, A_t = |a_t| / max_t |a_t| (the clip's maximum; fps cancels here). Per side, the
  horizontal per-frame displacement (metres, not divided by dt) of the ankle and toe joints
  between frames t+1 and t+2, d_{t,j} = |x_{t+2,j}.xy - x_{t+1,j}.xy|, and
  L_t = min(d_{t,7}, d_{t,10}) (left ankle, left foot), R_t = min(d_{t,8}, d_{t,11}) (right).
  pfc = 10000 * mean_t (L_t * R_t * A_t). EDGE averages the unscaled score over a dataset and
  multiplies that mean by 10000; the mean of our per-clip values over clips is the same number.
  EDGE fixes dt = 1/30 s; the displacement term is per frame, so compare clips at one frame rate.
  A clip whose root never accelerates (max |a_t| = 0, where EDGE divides by zero) scores 0.
- ``jitter`` (m/s^3): mean over frames t = 0..T-4 and the 22 HumanML3D joints of the jerk
  magnitude |x_{t+3} - 3 x_{t+2} + 3 x_{t+1} - x_t| * fps^3.
- ``bone_std_mm``: 1000 * mean over the 21 bones of the 22 HumanML3D joints (joint j and its SMPL
  parent) of the standard deviation over frames (population, ddof = 0) of the bone's length.
- ``mpjpe_mm(a, b)`` = 1000 * mean over frames and joints of |a_{t,j} - b_{t,j}|, over the 22
  HumanML3D joints, or all 24 when both clips have 24.

Clips need at least 4 frames (jerk is a third difference). ``motion_metrics`` poses the bodies with
``morph_warp.motion.kinematics.pose_bodies`` and uses ``smpl_body_shapes`` by default.
"""

from __future__ import annotations

import math

import numpy as np

from morph_warp.kernels.mpjpe import mpjpe_per_frame
from morph_warp.kernels.shape_height import shape_height
from morph_warp.kernels.skate import CONTACT_EPS_M, skate_per_transition
from morph_warp.motion.body_shapes import BodyShapes, smpl_body_shapes
from morph_warp.motion.kinematics import forward_kinematics, inverse_kinematics, pose_bodies
from morph_warp.motion.skeleton import (
    HUMANML3D_JOINT_COUNT,
    LEFT_ANKLE,
    LEFT_FOOT,
    RIGHT_ANKLE,
    RIGHT_FOOT,
    SMPL_JOINT_COUNT,
    smpl_skeleton,
)

MIN_FRAMES = 4
PFC_SCALE = 10000.0


def ordered_mean(values) -> float:
    """The mean of all ``values`` (flattened, float64), summed strictly in order, first to last.

    NumPy's own sums (``mean``, ``sum``) add in an order that follows the array's memory layout, so the same
    numbers gave means differing in the last bit between refine's process, where an MDM file's clips are
    (J, 3, T) arrays seen as (T, J, 3), and its worker processes, where they arrive C-contiguous. A running
    sum (``cumsum``) over the C-order flattening adds in one order whatever the layout.
    """
    v = np.asarray(values, dtype=np.float64).ravel()
    if v.size == 0:
        raise ValueError("the mean of no values is undefined")
    return float(np.cumsum(v)[-1]) / v.size


def _ordered_std(values) -> float:
    """Population standard deviation (ddof = 0) of ``values`` from :func:`ordered_mean` sums."""
    v = np.asarray(values, dtype=np.float64).ravel()
    return math.sqrt(ordered_mean((v - ordered_mean(v)) ** 2))


def _joints(name: str, joints) -> np.ndarray:
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim != 3 or j.shape[-1] != 3 or j.shape[1] not in (HUMANML3D_JOINT_COUNT, SMPL_JOINT_COUNT):
        raise ValueError(f"{name} must be (T, 22 or 24, 3) joint positions, got {j.shape}")
    if not np.all(np.isfinite(j)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return j


def _fps(fps) -> float:
    fps = float(fps)
    if not np.isfinite(fps) or fps <= 0:
        raise ValueError(f"fps must be a positive number, got {fps}")
    return fps


def pfc_score(joints, fps: float) -> float:
    """EDGE's physical foot contact score of one clip, times 10000 (module docstring).

    Args:
        joints: (T, J, 3) joint positions, SMPL order (J >= 12), world Z-up metres, T >= 3.
        fps: frames per second.

    Returns:
        The score (dimensionless per EDGE's scaling; lower is better); 0 if the root never accelerates.
    """
    x = np.asarray(joints, dtype=np.float64)
    dt = 1.0 / _fps(fps)
    if x.ndim != 3 or x.shape[1] <= RIGHT_FOOT or x.shape[0] < 3:
        raise ValueError(f"joints must be (T >= 3, J >= 12, 3), got {x.shape}")
    root_v = (x[1:, 0] - x[:-1, 0]) / dt
    root_a = (root_v[1:] - root_v[:-1]) / dt
    root_a[:, 2] = np.maximum(root_a[:, 2], 0.0)
    acc = np.linalg.norm(root_a, axis=-1)
    peak = acc.max()
    if peak == 0.0:
        return 0.0
    acc = acc / peak
    feet = x[:, [LEFT_ANKLE, LEFT_FOOT, RIGHT_ANKLE, RIGHT_FOOT], :2]
    step = np.linalg.norm(feet[2:] - feet[1:-1], axis=-1)  # (T-2, 4) metres per frame
    left = np.minimum(step[:, 0], step[:, 1])
    right = np.minimum(step[:, 2], step[:, 3])
    return float(PFC_SCALE * ordered_mean(left * right * acc))


def jitter(joints, fps: float) -> float:
    """Mean jerk magnitude over frames and the 22 HumanML3D joints, m/s^3 (module docstring)."""
    x = _joints("joints", joints)[:, :HUMANML3D_JOINT_COUNT]
    fps = _fps(fps)
    if x.shape[0] < MIN_FRAMES:
        raise ValueError(f"jitter needs at least {MIN_FRAMES} frames, got {x.shape[0]}")
    jerk = x[3:] - 3.0 * x[2:-1] + 3.0 * x[1:-2] - x[:-3]
    return float(ordered_mean(np.linalg.norm(jerk, axis=-1)) * fps**3)


def bone_length_std_mm(joints) -> float:
    """Mean over the 21 bones of the 22 HumanML3D joints of the std over time of its length, mm."""
    x = _joints("joints", joints)[:, :HUMANML3D_JOINT_COUNT]
    parents = smpl_skeleton().parents[:HUMANML3D_JOINT_COUNT]
    child = np.arange(1, HUMANML3D_JOINT_COUNT)
    lengths = np.linalg.norm(x[:, child] - x[:, parents[child]], axis=-1)  # (T, 21)
    return float(1000.0 * ordered_mean([_ordered_std(lengths[:, k]) for k in range(lengths.shape[1])]))


def contact_metrics(height, foot_points, eps: float = CONTACT_EPS_M, device="cpu") -> dict:
    """Penetrate, Float and Skate from the lowest heights and the foot lowest points.

    Args:
        height: (T,) h_t, metres above the floor.
        foot_points: (T, K, 3) foot surface points (x, y, h), world Z-up metres.
        eps: contact threshold, metres.
        device: Warp device for the skate kernel.

    Returns:
        dict with penetrate_mm, float_mm, skate_mm (mm per frame) as floats.
    """
    h = np.asarray(height, dtype=np.float64)
    skate = skate_per_transition(foot_points, eps, device).astype(np.float64)
    return {
        "penetrate_mm": float(1000.0 * ordered_mean(np.maximum(0.0, -h))),
        "float_mm": float(1000.0 * ordered_mean(np.maximum(0.0, h - eps))),
        "skate_mm": float(1000.0 * ordered_mean(skate)) if skate.size else 0.0,
    }


def clip_metrics(joints, body_transforms, fps: float, shapes: BodyShapes | None = None, device="cpu") -> dict:
    """All physical-plausibility metrics of one clip (definitions in the module docstring).

    Args:
        joints: (T, J, 3) joint positions, J = 22 or 24 (SMPL order), world Z-up metres.
        body_transforms: (T, B, 7) body frames (px, py, pz, qx, qy, qz, qw) of the humanoid posed by
            the clip, world Z-up metres (``morph_warp.motion.kinematics.pose_bodies``).
        fps: frames per second of the clip.
        shapes: the collision-shape table (default: ``smpl_body_shapes()``).
        device: Warp device for the kernels ("cpu", "cuda:0", None for Warp's default).

    Returns:
        dict of floats: penetrate_mm, float_mm, skate_mm (mm per frame), pfc, jitter (m/s^3),
        bone_std_mm.

    Raises:
        ValueError: on malformed inputs, mismatched frame counts or fewer than 4 frames.
    """
    x = _joints("joints", joints)
    fps = _fps(fps)
    bt = np.asarray(body_transforms)
    if bt.ndim != 3 or bt.shape[0] != x.shape[0]:
        raise ValueError(f"body_transforms must be (T={x.shape[0]}, B, 7), got {bt.shape}")
    if x.shape[0] < MIN_FRAMES:
        raise ValueError(f"a clip needs at least {MIN_FRAMES} frames, got {x.shape[0]}")
    if shapes is None:
        shapes = smpl_body_shapes()
    height, foot_points = shape_height(shapes, bt, device)
    out = contact_metrics(height, foot_points, CONTACT_EPS_M, device)
    out["pfc"] = pfc_score(x, fps)
    out["jitter"] = jitter(x, fps)
    out["bone_std_mm"] = bone_length_std_mm(x)
    return out


def metric_device(fallback: str = "cpu") -> str:
    """Warp device for per-clip metric kernels: "cpu" when this Warp build has its CPU backend (small
    per-clip launches are cheapest there), else ``fallback`` (e.g. the simulation's "cuda": some
    Warp builds ship without the LLVM CPU JIT)."""
    import warp as wp

    from morph_warp.kernels.runtime import init_warp

    init_warp()
    return "cpu" if wp.is_cpu_available() else str(fallback)


def mpjpe_mm(a, b, device="cpu") -> float:
    """MPJPE between two clips, mm: over the 22 HumanML3D joints, or 24 when both have 24.

    Args:
        a, b: (T, J, 3) joint positions (J = 22 or 24 each), world metres, same T.
        device: Warp device for the kernel.
    """
    a = _joints("a", a)
    b = _joints("b", b)
    if a.shape[0] != b.shape[0]:
        raise ValueError(f"a and b must have the same number of frames, got {a.shape[0]} and {b.shape[0]}")
    if a.shape[0] == 0:
        raise ValueError("MPJPE of empty clips is undefined")
    joints = min(a.shape[1], b.shape[1])
    joints = SMPL_JOINT_COUNT if joints == SMPL_JOINT_COUNT else HUMANML3D_JOINT_COUNT
    per_frame = mpjpe_per_frame(a[:, :joints], b[:, :joints], device).astype(np.float64)
    return float(1000.0 * ordered_mean(per_frame))


def motion_metrics(motion, device="cpu", shapes: BodyShapes | None = None, fk=None) -> dict:
    """:func:`clip_metrics` of a ``morph_warp.motion.Motion``.

    The humanoid's bodies are posed by ``morph_warp.motion.kinematics.pose_bodies(motion)``; the
    default shapes are ``smpl_body_shapes(motion.skeleton)``. Adds ``ik_residual_mm``: the mean
    distance (mm) between the motion's joints and the SMPL skeleton posed by its rotations (or, for
    joint-only motion, retargeted to its joints by inverse kinematics). ``fk``: the caller's
    ``forward_kinematics(motion.rotations, motion.root_translation, motion.skeleton)``, if it has it.
    """
    if shapes is None:
        shapes = smpl_body_shapes(motion.skeleton)
    if motion.rotations is None:
        ik = inverse_kinematics(motion.joints, motion.skeleton)
        bodies, residual = pose_bodies(motion, ik), ik.residual_m
    else:
        if fk is None:
            fk = forward_kinematics(motion.rotations, motion.root_translation, motion.skeleton)
        bodies = pose_bodies(motion, fk=fk)
        residual = np.linalg.norm(fk[1][:, : motion.joint_count] - motion.joints, axis=-1)
    out = clip_metrics(motion.joints, bodies, motion.fps, shapes, device)
    out["ik_residual_mm"] = float(ordered_mean(residual) * 1000.0)
    return out
