"""Joint limits and hinge order of the SMPL humanoid, per SMPL joint (numpy only).

Shared by the humanoid asset generator (``morph_warp.sim.humanoid_asset``), the joint-coordinate
conversion and the procedural motion generator, which must respect the same limits.
"""

from __future__ import annotations

import numpy as np

from morph_warp.motion.skeleton import smpl_skeleton

# composition order of the three hinges of each body (axis indices 0 = x, 1 = y, 2 = z)
_SHOULDER_ORDER = (2, 0, 1)
HINGE_ORDER = {
    name: (_SHOULDER_ORDER if name.endswith("_shoulder") else (0, 1, 2))
    for name in smpl_skeleton().names[1:]
}

# Joint ranges in radians for the LEFT side and the midline, per axis (x, y, z), independent of
# the hinge order. Signs follow the rest frame (x left, y back, z up): hip flexion is -x (thigh
# forwards), knee flexion +x, ankle dorsiflexion -x, spine flexion +x, left hip abduction -y,
# left shoulder: -y raises the arm, +y lowers it, -z swings it forwards; left elbow flexion -z,
# left wrist flexion (towards the palm, which faces down at rest) +y. Right-side ranges are the
# mirror image: x unchanged, y and z negated (a reflection x -> -x maps Rx(a) Ry(b) Rz(c) onto
# Rx(a) Ry(-b) Rz(-c)).
_LEFT_AND_MIDLINE_RANGES = {
    "hip": ((-2.5, 0.6), (-1.2, 0.6), (-1.0, 1.0)),
    "knee": ((-0.1, 2.7), (-0.2, 0.2), (-0.5, 0.5)),
    "ankle": ((-0.7, 1.0), (-0.5, 0.5), (-0.6, 0.6)),
    "foot": ((-1.0, 0.6), (-0.2, 0.2), (-0.3, 0.3)),
    "spine1": ((-0.5, 0.9), (-0.5, 0.5), (-0.6, 0.6)),
    "spine2": ((-0.5, 0.9), (-0.5, 0.5), (-0.6, 0.6)),
    "spine3": ((-0.5, 0.9), (-0.5, 0.5), (-0.6, 0.6)),
    "neck": ((-0.7, 0.9), (-0.6, 0.6), (-0.9, 0.9)),
    "head": ((-0.6, 0.7), (-0.5, 0.5), (-0.9, 0.9)),
    "collar": ((-0.4, 0.4), (-0.6, 0.4), (-0.6, 0.4)),
    "shoulder": ((-1.5, 1.5), (-1.7, 1.7), (-2.8, 1.8)),
    "elbow": ((-1.6, 1.6), (-0.3, 0.3), (-2.7, 0.1)),
    "wrist": ((-0.8, 0.8), (-1.2, 1.3), (-0.5, 0.5)),
    "hand": ((-0.3, 0.3), (-0.8, 0.8), (-0.3, 0.3)),
}


def joint_group(name: str) -> str:
    """The joint group of an SMPL joint name: ``left_knee`` -> ``knee``, ``spine2`` -> ``spine2``."""
    for prefix in ("left_", "right_"):
        if name.startswith(prefix):
            return name[len(prefix):]
    return name


def joint_ranges(name: str) -> np.ndarray:
    """(3, 2) float64 lower/upper limits in radians about the body's x, y, z axes for SMPL joint ``name``."""
    r = np.array(_LEFT_AND_MIDLINE_RANGES[joint_group(name)], dtype=np.float64)
    if name.startswith("right_"):
        r[1:] = -r[1:, ::-1]
    return r
