"""From a finished :class:`~morph_warp.motion.procedural.timeline.Timeline` to a planted Motion.

1. Upper body and toes: the timeline's left-semantic angles, turned into actual per-axis angles,
   clipped to the humanoid's joint limits and composed in hinge order.
2. Pelvis: rotation Rz(yaw) Rx(pitch) Ry(roll), position (root_xy, height); where a planted foot
   would be out of the leg's reach the pelvis is lowered (by a smoothed, never-smaller amount).
3. Legs: two-bone inverse kinematics from each hip to its ankle target (the ball of the foot plus
   the rotated ball-to-ankle offset), the knee bending about its x axis towards the foot's heading,
   then the ankle turning the foot to its planned orientation; hip, knee and ankle angles are
   clipped to the joint limits.
4. Planting (``planting``): stance feet locked horizontally, the lowest body point on the floor.

The joints come from forward kinematics on the SMPL skeleton, so bone lengths are exact.
"""

from __future__ import annotations

import numpy as np

from morph_warp.motion import quat
from morph_warp.motion.body_shapes import smpl_body_shapes
from morph_warp.motion.kinematics import forward_kinematics, pose_bodies
from morph_warp.motion.motion import Motion
from morph_warp.motion.procedural.ik import two_bone_ik
from morph_warp.motion.procedural.planting import floor_offsets, foot_points, lock_feet
from morph_warp.motion.procedural.rig import (
    ANKLE,
    HIP,
    KNEE,
    LIMITS,
    SIDE_SIGN,
    angles_to_rotations,
    axis_rotation,
    clamp_angles,
    rig,
    rotations_to_angles,
)
from morph_warp.motion.procedural.timeline import Timeline
from morph_warp.motion.surface import lowest_height

_X = np.array([1.0, 0.0, 0.0])
_REACH_MARGIN = 0.995  # planted feet are kept a little inside the legs' reach


def _dilate_smooth(x: np.ndarray, radius: int) -> np.ndarray:
    """A smooth curve >= x: a running maximum of radius 2r frames, then two box means of radius r."""
    if radius < 1 or not np.any(x > 0):
        return x
    pad = np.pad(x, 2 * radius, mode="edge")
    win = np.lib.stride_tricks.sliding_window_view(pad, 4 * radius + 1).max(axis=-1)  # radius 2r
    kernel = np.ones(2 * radius + 1) / (2 * radius + 1)
    win = np.convolve(np.pad(win, radius, mode="edge"), kernel, mode="valid")
    return np.convolve(np.pad(win, radius, mode="edge"), kernel, mode="valid")


def pelvis_rotation(tl: Timeline) -> np.ndarray:
    """(T, 4) pelvis world rotations Rz(yaw) Rx(pitch) Ry(roll) of the timeline."""
    return quat.multiply(quat.multiply(axis_rotation(2, tl.yaw), axis_rotation(0, tl.pitch)), axis_rotation(1, tl.roll))


def solve_pose(tl: Timeline) -> tuple[np.ndarray, np.ndarray]:
    """Local rotations and root translation of a timeline (steps 1-3 of the module docstring).

    Returns:
        rotations (T, 24, 4) float64 local (x, y, z, w); root (T, 3) float64 pelvis position, Z-up m.
    """
    r = rig()
    off = r.offsets
    angles = clamp_angles(tl.angles * SIDE_SIGN)
    local = angles_to_rotations(angles)
    g_pelvis = pelvis_rotation(tl)
    local[:, 0] = g_pelvis
    root = np.concatenate([tl.root_xy, tl.height[:, None]], axis=-1)

    g_foot = [quat.multiply(axis_rotation(2, tl.foot_yaw[s]), axis_rotation(0, tl.foot_pitch[s])) for s in (0, 1)]
    ankle = [tl.foot[s] + quat.rotate(g_foot[s], r.ankle_from_ball[s]) for s in (0, 1)]

    # lower the pelvis where a planted foot would be out of reach
    drop = np.zeros(tl.frames)
    for s in (0, 1):
        hip = root + quat.rotate(g_pelvis, off[HIP[s]])
        dh2 = np.sum((hip[:, :2] - ankle[s][:, :2]) ** 2, axis=-1)
        dv = hip[:, 2] - ankle[s][:, 2]
        reach = _REACH_MARGIN * r.leg_reach[s]
        need = dv - np.sqrt(np.maximum(reach * reach - dh2, 0.0))
        # planted feet, and swinging feet about to land or just lifted (so the drop starts early)
        low = tl.contact[s] | (tl.foot[s, :, 2] < 0.02)
        need = np.where(low & (dh2 + dv * dv > reach * reach), need, 0.0)
        drop = np.maximum(drop, need)
    root[:, 2] -= _dilate_smooth(drop, max(1, int(round(0.035 * tl.fps))))

    for s in (0, 1):
        h, k, a = HIP[s], KNEE[s], ANKLE[s]
        hip = root + quat.rotate(g_pelvis, off[h])
        yaw = tl.foot_yaw[s]
        knee_axis = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=-1)
        g_hip, theta = two_bone_ik(hip, ankle[s], off[k], off[a], _X, 1.0, knee_axis, r.leg_reach[s],
                                   tuple(LIMITS[k, 0]))
        hip_local = quat.multiply(quat.conjugate(g_pelvis), g_hip)
        hip_ang = np.clip(rotations_to_angles(hip_local[:, None], [h])[:, 0], LIMITS[h, :, 0], LIMITS[h, :, 1])
        local[:, h] = angles_to_rotations(hip_ang[:, None], [h])[:, 0]
        local[:, k] = axis_rotation(0, theta)
        g_knee = quat.multiply(quat.multiply(g_pelvis, local[:, h]), local[:, k])
        ankle_local = quat.multiply(quat.conjugate(g_knee), g_foot[s])
        ankle_ang = np.clip(rotations_to_angles(ankle_local[:, None], [a])[:, 0], LIMITS[a, :, 0], LIMITS[a, :, 1])
        local[:, a] = angles_to_rotations(ankle_ang[:, None], [a])[:, 0]
    return local, root


def plant(
    rotations: np.ndarray, root: np.ndarray, contact: np.ndarray, fps: float, shapes=None
) -> tuple[np.ndarray, np.ndarray]:
    """Lock planted feet and put the body on the floor by moving the root (``planting`` module).

    Args:
        rotations: (T, 24, 4) local rotations on the SMPL skeleton.
        root: (T, 3) root translation, metres.
        contact: (T, 2) bool, left/right foot planted.
        fps: frames per second.
        shapes: collision shapes (default ``smpl_body_shapes()``).

    Returns:
        root (T, 3) float64 corrected root translation and joints (T, 24, 3) float64 world positions.
    """
    shapes = smpl_body_shapes() if shapes is None else shapes
    _, pos = forward_kinematics(rotations, root)
    locked = lock_feet(root, foot_points(pos), contact)
    pos = pos + (locked - root)[:, None]
    moved = Motion(joints=pos, fps=fps, rotations=rotations, root_translation=locked)
    height = lowest_height(shapes, pose_bodies(moved))
    dz = floor_offsets(height, np.any(contact, axis=1))
    locked[:, 2] += dz
    pos[..., 2] += dz[:, None]
    return locked, pos


def build_motion(tl: Timeline, name: str = "", condition: str = "", source: dict | None = None) -> Motion:
    """The planted Motion of a timeline: 24 joints, rotations and root translation, at ``tl.fps``."""
    rotations, root = solve_pose(tl)
    root, joints = plant(rotations, root, tl.contact.T, tl.fps)
    return Motion(joints=joints, fps=tl.fps, rotations=rotations, root_translation=root,
                  condition=condition, name=name, source=dict(source or {}))
