"""Collision shapes of the simulated humanoid, as a table shared by the MJCF generator and the metrics.

Each shape is rigidly attached to one body (one body per SMPL joint). Shape frames are given in the
body frame; a body frame sits at its joint, aligned with the world axes in the rest pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from morph_warp.motion.skeleton import smpl_skeleton

SPHERE, CAPSULE, BOX = 0, 1, 2


@dataclass(frozen=True)
class BodyShapes:
    """A table of S collision shapes.

    Attributes:
        body: (S,) int32 index of the body (SMPL joint) each shape is attached to.
        kind: (S,) int32 SPHERE, CAPSULE or BOX.
        pos: (S, 3) float64 shape centre in the body frame, metres.
        quat: (S, 4) float64 shape orientation in the body frame, (x, y, z, w).
        size: (S, 3) float64; sphere: (radius, 0, 0); capsule: (radius, half_length, 0) with the
            segment along the shape's local z axis; box: half extents (hx, hy, hz).
        foot: (4,) int32 indices of the left foot, left toe, right foot, right toe shapes (for Skate).
        names: shape names, length S.
    """

    body: np.ndarray
    kind: np.ndarray
    pos: np.ndarray
    quat: np.ndarray
    size: np.ndarray
    foot: np.ndarray
    names: tuple

    @property
    def count(self) -> int:
        return int(self.body.shape[0])


# --- the SMPL humanoid's shapes --------------------------------------------------------------------
# Sizes in metres. Capsules run along the bone from a body's joint to its child joint, the segment
# inset at both ends by a fraction of the bone length; (body, child, radius, start, end fractions).
_BONE_CAPSULES = (
    ("left_hip", "left_knee", 0.070, 0.10, 0.90),
    ("right_hip", "right_knee", 0.070, 0.10, 0.90),
    ("left_knee", "left_ankle", 0.050, 0.08, 0.92),
    ("right_knee", "right_ankle", 0.050, 0.08, 0.92),
    ("spine1", "spine2", 0.100, 0.10, 0.90),
    ("spine2", "spine3", 0.105, 0.00, 1.00),
    ("spine3", "neck", 0.110, 0.15, 0.45),
    ("neck", "head", 0.050, 0.00, 0.80),
    ("left_collar", "left_shoulder", 0.050, 0.20, 0.80),
    ("right_collar", "right_shoulder", 0.050, 0.20, 0.80),
    ("left_shoulder", "left_elbow", 0.045, 0.10, 0.90),
    ("right_shoulder", "right_elbow", 0.045, 0.10, 0.90),
    ("left_elbow", "left_wrist", 0.040, 0.08, 0.92),
    ("right_elbow", "right_wrist", 0.040, 0.08, 0.92),
    ("left_wrist", "left_hand", 0.035, 0.20, 0.80),
    ("right_wrist", "right_hand", 0.035, 0.20, 0.80),
)
_PELVIS_RADIUS = 0.10
_HEAD_RADIUS = 0.10
_HEAD_CENTRE = (0.0, -0.01, 0.08)  # above the SMPL head joint, slightly forward (-Y)
_HAND_RADIUS = 0.04
_HAND_REACH = 0.45  # hand sphere centre beyond the hand joint, in units of the wrist-to-hand bone
# feet (the character faces -Y): the ankle body's box runs from the heel to the toe base (the SMPL
# foot joint), the foot body's box from the toe base to the toe tips; both bottoms lie on the sole.
_SOLE_BELOW_TOE_BASE = 0.02  # sole height below the lower toe-base joint of the rest pose
_HEEL_BEHIND_ANKLE = 0.055
_FOOT_HALF_WIDTH = 0.045
_FOOT_TOP_BELOW_ANKLE = 0.015
_TOE_LENGTH = 0.06
_TOE_BACK_OVERLAP = 0.01
_TOE_TOP_ABOVE_TOE_BASE = 0.015


def _z_to(direction: np.ndarray) -> np.ndarray:
    """Quaternion (x, y, z, w) of the shortest rotation taking +Z onto ``direction`` (3,)."""
    d = direction / np.linalg.norm(direction)
    c = np.cross([0.0, 0.0, 1.0], d)
    q = np.array([c[0], c[1], c[2], 1.0 + d[2]])
    if q[3] < 1e-9:  # antiparallel: half turn about X
        return np.array([1.0, 0.0, 0.0, 0.0])
    return q / np.linalg.norm(q)


def smpl_body_shapes(skeleton=None) -> BodyShapes:
    """Collision shapes of the SMPL humanoid, one per body, sized from the skeleton (:func:`build_smpl_body_shapes`).

    The table is built once per distinct skeleton and shared (its arrays are read-only): the metrics and the
    preprocessing ask for it once a clip, and building it cost about 1.6 ms, 15% of preparing a 10 s clip.
    """
    sk = skeleton if skeleton is not None else smpl_skeleton()
    key = (tuple(sk.names), np.asarray(sk.parents).tobytes(), np.asarray(sk.offsets, np.float64).tobytes())
    shapes = _SHAPES_CACHE.get(key)
    if shapes is None:
        if len(_SHAPES_CACHE) >= _SHAPES_CACHE_SIZE:
            _SHAPES_CACHE.pop(next(iter(_SHAPES_CACHE)))
        shapes = _SHAPES_CACHE[key] = build_smpl_body_shapes(sk)
    return shapes


_SHAPES_CACHE: dict = {}
_SHAPES_CACHE_SIZE = 16


def build_smpl_body_shapes(skeleton=None) -> BodyShapes:
    """Collision shapes of the SMPL humanoid, one per body, sized from the skeleton.

    Shape ``i`` is attached to body ``i`` (SMPL joint order) and is named after it:

    - capsules along the bones of the legs (thigh hip -> knee r 7 cm, shin knee -> ankle r 5 cm),
      spine (r 10-11 cm), neck, collars, arms (upper arm r 4.5 cm, forearm r 4 cm) and palms;
    - spheres for the pelvis (r 10 cm), head (r 10 cm) and hands (r 4 cm);
    - boxes for the feet: the ankle body's box from the heel to the toe base (SMPL's foot joint),
      the foot body's box from the toe base to the toe tips.

    In the rest pose (all local rotations identity) the four foot boxes are axis aligned with their
    bottoms on one plane (2 cm below the lower toe-base joint), and that plane holds the lowest
    points of the whole body. Body frames sit at the joints, aligned with the world at rest.

    Args:
        skeleton: a 24-joint SMPL :class:`~morph_warp.motion.skeleton.Skeleton` (default: the SMPL
            neutral skeleton, Z-up metres, facing -Y).

    Returns:
        BodyShapes with S = 24 shapes; ``foot`` = (left ankle box, left toe box, right ankle box,
        right toe box) = (7, 10, 8, 11).
    """
    sk = skeleton if skeleton is not None else smpl_skeleton()
    if sk.joint_count != 24:
        raise ValueError(f"the SMPL humanoid needs a 24-joint skeleton, got {sk.joint_count}")
    rest = sk.rest_positions()
    n = sk.joint_count
    kind = np.zeros(n, dtype=np.int32)
    pos = np.zeros((n, 3))
    rot = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    size = np.zeros((n, 3))

    for body, child, radius, start, end in _BONE_CAPSULES:
        b, c = sk.index(body), sk.index(child)
        bone = sk.offsets[c]
        kind[b] = CAPSULE
        pos[b] = bone * 0.5 * (start + end)
        rot[b] = _z_to(bone)
        size[b] = (radius, 0.5 * (end - start) * np.linalg.norm(bone), 0.0)

    pelvis = sk.index("pelvis")
    kind[pelvis] = SPHERE
    size[pelvis, 0] = _PELVIS_RADIUS
    head = sk.index("head")
    kind[head] = SPHERE
    pos[head] = _HEAD_CENTRE
    size[head, 0] = _HEAD_RADIUS
    for side in ("left", "right"):
        hand = sk.index(f"{side}_hand")
        kind[hand] = SPHERE
        pos[hand] = _HAND_REACH * sk.offsets[hand]
        size[hand, 0] = _HAND_RADIUS

    sole_z = min(rest[sk.index("left_foot"), 2], rest[sk.index("right_foot"), 2]) - _SOLE_BELOW_TOE_BASE
    for side in ("left", "right"):
        ankle, toe = sk.index(f"{side}_ankle"), sk.index(f"{side}_foot")
        toe_offset = sk.offsets[toe]  # toe base relative to the ankle
        # ankle box: heel (+Y, behind the ankle) to the toe base, sole to just below the ankle
        y0, y1 = toe_offset[1], _HEEL_BEHIND_ANKLE
        z0, z1 = sole_z - rest[ankle, 2], -_FOOT_TOP_BELOW_ANKLE
        kind[ankle] = BOX
        pos[ankle] = (0.5 * toe_offset[0], 0.5 * (y0 + y1), 0.5 * (z0 + z1))
        size[ankle] = (_FOOT_HALF_WIDTH, 0.5 * (y1 - y0), 0.5 * (z1 - z0))
        # toe box: from just behind the toe base forward (-Y) to the toe tips
        y0, y1 = -_TOE_LENGTH, _TOE_BACK_OVERLAP
        z0, z1 = sole_z - rest[toe, 2], _TOE_TOP_ABOVE_TOE_BASE
        kind[toe] = BOX
        pos[toe] = (0.0, 0.5 * (y0 + y1), 0.5 * (z0 + z1))
        size[toe] = (_FOOT_HALF_WIDTH, 0.5 * (y1 - y0), 0.5 * (z1 - z0))

    foot = np.array([sk.index("left_ankle"), sk.index("left_foot"), sk.index("right_ankle"), sk.index("right_foot")],
                    dtype=np.int32)
    arrays = (np.arange(n, dtype=np.int32), kind, pos, rot, size, foot)
    for a in arrays:
        a.setflags(write=False)
    return BodyShapes(body=arrays[0], kind=kind, pos=pos, quat=rot, size=size, foot=foot, names=tuple(sk.names))
