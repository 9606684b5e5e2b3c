"""Augmenting any motion set: mirroring, heading rotation, speed change, splicing.

All functions take and return ``Motion`` objects (Z-up metres), keep the fps unless stated, and
record what they did in ``source["augment"]`` (a list). Motions with rotations are transformed in
rotation space and their joints rebuilt by forward kinematics (bone lengths stay exact); joint-only
motions are transformed on their joints.
"""

from __future__ import annotations

import re

import numpy as np

from morph_warp.motion import quat
from morph_warp.motion.kinematics import forward_kinematics
from morph_warp.motion.motion import Motion
from morph_warp.motion.resample import resample
from morph_warp.motion.skeleton import SMPL_MIRROR

_SIDE_WORDS = re.compile(r"\b(left|right|clockwise|counterclockwise|counter-clockwise)\b", re.IGNORECASE)
_SWAP = {"left": "right", "right": "left", "clockwise": "counterclockwise", "counterclockwise": "clockwise",
         "counter-clockwise": "clockwise"}


def _recorded(motion: Motion, **entry) -> dict:
    source = dict(motion.source)
    source["augment"] = list(source.get("augment", [])) + [entry]
    return source


def _fk_joints(rotations: np.ndarray, root: np.ndarray, motion: Motion) -> np.ndarray:
    _, joints = forward_kinematics(rotations, root, motion.skeleton)
    return joints[:, : motion.joint_count]


def replant(motion: Motion) -> Motion:
    """A clip with rotations (24-joint SMPL skeleton) with its planted feet locked and its lowest
    body point on the floor again: contacts detected (feet low and slow,
    ``morph_warp.motion.procedural.planting.detect_contacts``), then
    ``morph_warp.motion.procedural.build.plant``. Other clips are returned unchanged."""
    from morph_warp.motion.procedural.build import plant
    from morph_warp.motion.procedural.planting import detect_contacts, foot_points

    if motion.rotations is None or motion.skeleton.joint_count != 24:
        return motion
    rotations = motion.rotations.astype(np.float64)
    _, full = forward_kinematics(rotations, motion.root_translation, motion.skeleton)
    contact = detect_contacts(foot_points(full), motion.fps)
    root, full = plant(rotations, motion.root_translation, contact, motion.fps)
    return motion.copy(joints=full[:, : motion.joint_count], root_translation=root)


def swap_sides(text: str) -> str:
    """A caption with left and right (and clockwise/counterclockwise) exchanged, case kept."""
    def repl(m):
        word = m.group(0)
        new = _SWAP[word.lower()]
        return new.capitalize() if word[0].isupper() else new

    return _SIDE_WORDS.sub(repl, text)


def mirror(motion: Motion, replant_feet: bool = True) -> Motion:
    """The motion reflected left/right (x -> -x in the world, left and right joints exchanged).

    Rotations: joint j takes the rotation of its mirror joint ``SMPL_MIRROR[j]`` with (qx, qy, qz, qw)
    -> (qx, -qy, -qz, qw) (the reflection of a rotation), the root translation's x is negated, and
    joints are rebuilt by FK (the SMPL skeleton is not exactly symmetric, so they differ from the
    reflected joints by millimetres; with ``replant_feet`` the result is :func:`replant`-ed so the
    few millimetres do not show as sliding or sinking feet). The condition's "left"/"right" are
    swapped.
    """
    j = motion.joint_count
    perm = np.asarray(SMPL_MIRROR[:j])
    flip = np.array([-1.0, 1.0, 1.0])
    joints = motion.joints[:, perm] * flip
    rotations = root = None
    if motion.rotations is not None:
        k = motion.rotations.shape[1]
        reflect = np.array([1.0, -1.0, -1.0, 1.0])  # a rotation seen in the mirror x -> -x
        rotations = motion.rotations[:, np.asarray(SMPL_MIRROR[:k])].astype(np.float64) * reflect
        root = motion.root_translation * flip
        joints = _fk_joints(rotations, root, motion)
    out = motion.copy(joints=joints, rotations=rotations, root_translation=root,
                      condition=swap_sides(motion.condition), name=f"{motion.name}_mirror" if motion.name else "",
                      source=_recorded(motion, op="mirror"))
    return replant(out) if replant_feet else out


def rotate_heading(motion: Motion, angle: float, pivot=None) -> Motion:
    """The motion turned by ``angle`` radians about the vertical axis through ``pivot`` (2,)
    (default: the first frame's root position); + turns it to the left (counterclockwise from above)."""
    q = quat.from_axis_angle(np.array([0.0, 0.0, float(angle)]))
    root0 = motion.root_translation[0] if motion.root_translation is not None else motion.joints[0, 0]
    centre = np.zeros(3)
    centre[:2] = np.asarray(pivot, dtype=np.float64) if pivot is not None else root0[:2]
    joints = centre + quat.rotate(q, motion.joints.astype(np.float64) - centre)
    rotations = root = None
    if motion.rotations is not None:
        rotations = motion.rotations.astype(np.float64).copy()
        rotations[:, 0] = quat.multiply(q, rotations[:, 0])
    if motion.root_translation is not None:  # a joint-only clip may carry one too: it turns with the joints
        root = centre + quat.rotate(q, motion.root_translation.astype(np.float64) - centre)
    return motion.copy(joints=joints, rotations=rotations, root_translation=root,
                       source=_recorded(motion, op="rotate_heading", angle=float(angle)))


def change_speed(motion: Motion, factor: float, replant_feet: bool = True) -> Motion:
    """The motion played ``factor`` times faster (> 1) or slower (< 1) at the same fps: resampled
    (``morph_warp.motion.resample.resample``) to ``fps / factor`` and labelled ``fps`` again; about
    ``frame_count / factor`` frames. Interpolating frames can let a landing foot dip or slide by
    millimetres; ``replant_feet`` (:func:`replant`) removes that."""
    factor = float(factor)
    if not factor > 0:
        raise ValueError(f"speed factor must be > 0, got {factor}")
    out = resample(motion, motion.fps / factor)
    joints = out.joints
    if out.rotations is not None:
        joints = _fk_joints(out.rotations, out.root_translation, out)
    out = out.copy(joints=joints, fps=motion.fps, source=_recorded(motion, op="change_speed", factor=factor))
    return replant(out) if replant_feet else out


def _facing_yaw(motion: Motion, frame: int) -> float:
    if motion.rotations is not None:
        f = quat.rotate(motion.rotations[frame, 0].astype(np.float64), np.array([0.0, -1.0, 0.0]))
    else:
        across = motion.joints[frame, 1] - motion.joints[frame, 2]
        f = np.array([across[1], -across[0]])
    # heading yaw: the facing (sin yaw, -cos yaw)
    return float(np.arctan2(f[0], -f[1]))


def _strip_subject(text: str) -> str:
    from morph_warp.motion.procedural.labels import SUBJECTS

    for s in SUBJECTS:
        if text.lower().startswith(s + " "):
            return text[len(s) + 1:]
    return text


def splice(first: Motion, second: Motion, blend_frames: int = 10, replant_feet: bool = True) -> Motion:
    """``first`` followed by ``second``, joined by a blended transition.

    ``second`` is turned and moved so that its first frame continues ``first`` at frame
    ``T1 - blend_frames`` (same heading, same root position on the floor plane; its heights kept);
    over those ``blend_frames`` the two overlap and are blended with a smoothstep weight (slerp of
    local rotations and lerp of the root, or lerp of joints for joint-only clips). With
    ``replant_feet`` (clips with rotations) the result is :func:`replant`-ed: feet planted in it
    are locked and the body put on the floor again, so the transition does not slide.

    Args:
        first, second: clips with the same joint count and both with or both without rotations;
            ``second`` is resampled to ``first.fps`` when their rates differ.
        blend_frames: overlap length, frames (>= 1, shorter than either clip).

    Returns:
        A Motion of ``T1 + T2 - blend_frames`` frames at ``first.fps``.
    """
    from morph_warp.motion.procedural.curves import smoothstep

    if first.joint_count != second.joint_count:
        raise ValueError(f"cannot splice {first.joint_count}-joint and {second.joint_count}-joint clips")
    if (first.rotations is None) != (second.rotations is None):
        raise ValueError("cannot splice a clip with rotations and a joint-only clip")
    if second.fps != first.fps:
        second = resample(second, first.fps)
    n = int(blend_frames)
    if not 1 <= n < min(first.frame_count, second.frame_count):
        raise ValueError(f"blend_frames must be in [1, {min(first.frame_count, second.frame_count) - 1}], got {n}")
    anchor = first.frame_count - n
    turn = _facing_yaw(first, anchor) - _facing_yaw(second, 0)
    root_b = second.root_translation[0] if second.rotations is not None else second.joints[0, 0]
    root_a = first.root_translation[anchor] if first.rotations is not None else first.joints[anchor, 0]
    b = rotate_heading(second, turn)
    shift = np.array([root_a[0] - root_b[0], root_a[1] - root_b[1], 0.0])
    b = b.translated(shift)
    w = smoothstep((np.arange(n) + 1.0) / (n + 1.0))
    if first.rotations is not None:
        rot_mid = quat.slerp(first.rotations[anchor:], b.rotations[:n], w[:, None])
        root_mid = (1 - w)[:, None] * first.root_translation[anchor:] + w[:, None] * b.root_translation[:n]
        rotations = np.concatenate([first.rotations[:anchor], rot_mid, b.rotations[n:]]).astype(np.float64)
        root = np.concatenate([first.root_translation[:anchor], root_mid, b.root_translation[n:]]).astype(np.float64)
        joints = _fk_joints(rotations, root, first)
    else:
        rotations = root = None
        mid = (1 - w)[:, None, None] * first.joints[anchor:] + w[:, None, None] * b.joints[:n]
        joints = np.concatenate([first.joints[:anchor], mid, b.joints[n:]])
    if first.condition and second.condition:
        condition = f"{first.condition}, and then {_strip_subject(second.condition)}"
    else:
        condition = first.condition or second.condition
    source = _recorded(first, op="splice", second=second.name, blend_frames=n)
    out = first.copy(joints=joints, rotations=rotations, root_translation=root, condition=condition,
                     name=f"{first.name}+{second.name}" if first.name or second.name else "", source=source)
    return replant(out) if replant_feet else out
