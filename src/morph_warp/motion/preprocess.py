"""Preprocessing before the simulator, as in the Morph paper's Algorithm 1.

1. Tilt: in the first frame, the body's tilt is the angle between the vertical and the line from
   the feet (midpoint of the two ankle-foot centres) to the centre of mass (segment-mass weighted
   joint positions). When it exceeds ``max_tilt_deg`` (paper: 10 degrees) the pelvis of every frame
   is rotated by the rotation that makes that line vertical: each pose turns about its own pelvis,
   and the pelvis path stays where it is. (Until 2026-12-17 the whole sequence was turned rigidly
   about the first frame's feet, path included: a clip that leans while it runs 23 m then climbed
   3.7 m, and on 5 travelling procedural clips the feet's lowest height per second spread over
   59-366 cm, 0-21 cm now; on the 4 shared MDM clips corrected, 9-57 cm, 3-19 cm now, 1.5-12 cm
   uncorrected.)
2. Floor: the whole sequence is shifted vertically so that the lowest point of the humanoid's body
   surface (its collision shapes, posed by frame 0) lies on the floor z = 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from morph_warp.motion import quat
from morph_warp.motion.body_shapes import smpl_body_shapes
from morph_warp.motion.kinematics import pose_bodies
from morph_warp.motion.motion import Motion
from morph_warp.motion.skeleton import LEFT_ANKLE, LEFT_FOOT, RIGHT_ANKLE, RIGHT_FOOT
from morph_warp.motion.surface import lowest_height

# share of body mass carried by each of the 22 HumanML3D joints' segments (after Winter's
# anthropometric tables, lumped onto the joint at the segment's proximal end; sums to 1)
_MASS_SHARE_22 = np.array(
    [
        0.142,  # pelvis
        0.100, 0.100,  # hips (thighs)
        0.100,  # spine1 (abdomen)
        0.0465, 0.0465,  # knees (shanks)
        0.080,  # spine2
        0.0145, 0.0145,  # ankles (feet)
        0.080,  # spine3 (chest)
        0.0, 0.0,  # toes
        0.030,  # neck
        0.010, 0.010,  # collars
        0.051,  # head
        0.028, 0.028,  # shoulders (upper arms)
        0.016, 0.016,  # elbows (forearms)
        0.006, 0.006,  # wrists (hands)
    ]
)
_MASS_SHARE_22 = _MASS_SHARE_22 / _MASS_SHARE_22.sum()


@dataclass
class PreprocessReport:
    """What preprocessing did to one clip.

    Attributes:
        tilt_deg: measured first-frame tilt, degrees.
        tilt_corrected: whether the sequence was rotated.
        height_shift_m: vertical shift applied (positive lifts the motion), metres.
    """

    tilt_deg: float
    tilt_corrected: bool
    height_shift_m: float


def centre_of_mass(joints: np.ndarray) -> np.ndarray:
    """Approximate centre of mass (..., 3) from joint positions (..., J, 3), J >= 22 (first 22 used)."""
    return np.einsum("...jk,j->...k", np.asarray(joints)[..., :22, :], _MASS_SHARE_22)


def first_frame_tilt(joints: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Tilt of frame 0: (angle in degrees, foot point (3,), foot-to-CoM unit vector (3,))."""
    j0 = np.asarray(joints[0], dtype=np.float64)
    feet = 0.25 * (j0[LEFT_ANKLE] + j0[LEFT_FOOT] + j0[RIGHT_ANKLE] + j0[RIGHT_FOOT])
    line = centre_of_mass(j0) - feet
    n = np.linalg.norm(line)
    if n < 1e-6:
        return 0.0, feet, np.array([0.0, 0.0, 1.0])
    line = line / n
    return float(np.degrees(np.arccos(np.clip(line[2], -1.0, 1.0)))), feet, line


def rotate_about(motion: Motion, rotation: np.ndarray, pivot: np.ndarray) -> Motion:
    """The motion turned by quaternions (4,) or (T, 4) about world points (3,) or (T, 3), frame by frame
    (a point (3,): a rigid turn of the whole sequence; the pelvis of every frame: each pose turned in place)."""
    rotation = np.broadcast_to(np.asarray(rotation, np.float64), (motion.frame_count, 4))
    pivot = np.broadcast_to(np.asarray(pivot, np.float64), (motion.frame_count, 3))
    joints = quat.rotate(rotation[:, None], motion.joints - pivot[:, None]) + pivot[:, None]
    out = motion.copy(joints=joints)
    if motion.rotations is not None:
        rots = motion.rotations.copy()
        rots[:, 0] = quat.multiply(rotation, rots[:, 0])
        out = out.copy(rotations=rots, root_translation=quat.rotate(rotation, motion.root_translation - pivot) + pivot)
    return out


def preprocess(motion: Motion, max_tilt_deg: float = 10.0, shapes=None) -> tuple[Motion, PreprocessReport]:
    """Algorithm 1 of the paper: tilt correction of every frame's pose, then frame 0 onto the floor.

    Args:
        motion: the input clip (not modified).
        max_tilt_deg: tilt above which the sequence is rotated upright (degrees).
        shapes: the humanoid's collision shapes (default: ``smpl_body_shapes()``).

    Returns:
        (the preprocessed copy, a PreprocessReport).
    """
    shapes = shapes or smpl_body_shapes()
    tilt, _, line = first_frame_tilt(motion.joints)
    corrected = tilt > max_tilt_deg
    out = motion
    if corrected:
        out = rotate_about(motion, quat.between(line, np.array([0.0, 0.0, 1.0])), motion.joints[:, 0])
    h0 = float(lowest_height(shapes, pose_bodies(out.frames(0, 1)))[0])
    out = out.translated([0.0, 0.0, -h0])
    out.source = dict(out.source, preprocess={"tilt_deg": tilt, "tilt_corrected": corrected, "height_shift_m": -h0})
    return out, PreprocessReport(tilt_deg=tilt, tilt_corrected=corrected, height_shift_m=-h0)
