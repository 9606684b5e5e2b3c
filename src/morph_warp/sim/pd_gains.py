"""PD gains of the SMPL humanoid's joint drives, per joint group.

Two published tables (stiffness kp in N m/rad, damping kd in N m s/rad, the same for the three
hinges of a joint):

- ``"morph"``, Morph's official code: hip, knee 500/50; ankle 400/40; toe 200/20; torso, spine,
  chest 1000/100; neck, head 100/10; thorax (collar), shoulder 400/40; elbow 300/30; wrist, hand 100/10.
- ``"phc"``, PHC: hip, knee, ankle 800/80; toe 500/50; torso, spine, chest 1000/100; neck, head,
  thorax, shoulder, elbow 500/50; wrist, hand 300/30.

Their group names map onto SMPL joints as: hip = left/right_hip, knee, ankle, toe = left/right_foot
(SMPL's foot joint is the toe base), torso = spine1, spine = spine2, chest = spine3, neck, head,
thorax = left/right_collar, shoulder, elbow, wrist, hand. The pelvis carries the free root joint and
has no drive (gains 0).
"""

from __future__ import annotations

import numpy as np

from morph_warp.motion.skeleton import smpl_skeleton
from morph_warp.sim.humanoid_asset import joint_group

# SMPL joint group (joint name without its side) -> the published tables' group name
_SMPL_TO_TABLE_GROUP = {
    "hip": "hip",
    "knee": "knee",
    "ankle": "ankle",
    "foot": "toe",
    "spine1": "torso",
    "spine2": "spine",
    "spine3": "chest",
    "neck": "neck",
    "head": "head",
    "collar": "thorax",
    "shoulder": "shoulder",
    "elbow": "elbow",
    "wrist": "wrist",
    "hand": "hand",
}

# (kp N m/rad, kd N m s/rad) per table group
PD_GAIN_TABLES = {
    "morph": {
        "hip": (500.0, 50.0),
        "knee": (500.0, 50.0),
        "ankle": (400.0, 40.0),
        "toe": (200.0, 20.0),
        "torso": (1000.0, 100.0),
        "spine": (1000.0, 100.0),
        "chest": (1000.0, 100.0),
        "neck": (100.0, 10.0),
        "head": (100.0, 10.0),
        "thorax": (400.0, 40.0),
        "shoulder": (400.0, 40.0),
        "elbow": (300.0, 30.0),
        "wrist": (100.0, 10.0),
        "hand": (100.0, 10.0),
    },
    "phc": {
        "hip": (800.0, 80.0),
        "knee": (800.0, 80.0),
        "ankle": (800.0, 80.0),
        "toe": (500.0, 50.0),
        "torso": (1000.0, 100.0),
        "spine": (1000.0, 100.0),
        "chest": (1000.0, 100.0),
        "neck": (500.0, 50.0),
        "head": (500.0, 50.0),
        "thorax": (500.0, 50.0),
        "shoulder": (500.0, 50.0),
        "elbow": (500.0, 50.0),
        "wrist": (300.0, 30.0),
        "hand": (300.0, 30.0),
    },
}


def pd_gains(table: str = "morph") -> tuple[np.ndarray, np.ndarray]:
    """Per-body PD gains of the SMPL humanoid.

    Args:
        table: ``"morph"`` (Morph's official code) or ``"phc"``.

    Returns:
        kp (24,) float64 N m/rad and kd (24,) float64 N m s/rad in SMPL joint order; each value
        applies to all three hinges of that body; the pelvis (free root) is 0.
    """
    if table not in PD_GAIN_TABLES:
        raise ValueError(f"unknown PD gain table {table!r}; expected one of {sorted(PD_GAIN_TABLES)}")
    gains = PD_GAIN_TABLES[table]
    names = smpl_skeleton().names
    kp = np.zeros(len(names))
    kd = np.zeros(len(names))
    for j, name in enumerate(names[1:], start=1):
        kp[j], kd[j] = gains[_SMPL_TO_TABLE_GROUP[joint_group(name)]]
    return kp, kd
