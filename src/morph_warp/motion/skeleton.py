"""The SMPL skeleton: joint names, parents and rest offsets.

The simulated humanoid has one body per SMPL joint (24); HumanML3D's 22 joints are the first 22.
Offsets are parent-relative rest-pose translations in our Z-up frame, metres; in the rest pose
every joint frame is aligned with the world axes (identity rotation), so a local rotation of
identity for all joints gives the T-pose-like SMPL template.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from morph_warp.motion.frames import yup_to_zup

HUMANML3D_JOINT_COUNT = 22
SMPL_JOINT_COUNT = 24


@dataclass(frozen=True)
class Skeleton:
    """A kinematic tree.

    Attributes:
        names: joint names, length J.
        parents: (J,) int, parent index of each joint, -1 for the root; parents precede children.
        offsets: (J, 3) float64, rest translation of each joint from its parent, Z-up metres;
            row 0 is the root's rest position.
    """

    names: tuple
    parents: np.ndarray
    offsets: np.ndarray

    @property
    def joint_count(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def children(self, j: int) -> list[int]:
        return [int(c) for c in np.nonzero(self.parents == j)[0]]

    def bone_lengths(self) -> np.ndarray:
        """(J,) rest length of the bone from each joint's parent to it (0 for the root)."""
        lengths = np.linalg.norm(self.offsets, axis=-1)
        lengths[self.parents < 0] = 0.0
        return lengths

    def rest_positions(self) -> np.ndarray:
        """(J, 3) world positions of the joints in the rest pose, Z-up metres."""
        p = np.zeros((self.joint_count, 3))
        for j in range(self.joint_count):
            pj = self.parents[j]
            p[j] = self.offsets[j] + (p[pj] if pj >= 0 else 0.0)
        return p

    def depth_levels(self) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
        """The non-root joints grouped by depth in the tree: per depth 1, 2, ..., (joints, their parents), int arrays.

        Every parent of a level is in an earlier level (or is a root), so kinematics can handle a whole level at once.

        Raises:
            ValueError: a joint's parent does not come before it.
        """
        if np.any(np.asarray(self.parents) >= np.arange(self.joint_count)):
            raise ValueError("every joint's parent must come before it")
        depth = np.zeros(self.joint_count, dtype=np.int64)
        for j in range(self.joint_count):
            pj = self.parents[j]
            depth[j] = depth[pj] + 1 if pj >= 0 else 0
        levels = []
        for d in range(1, int(depth.max(initial=0)) + 1):
            joints = np.nonzero(depth == d)[0]
            levels.append((joints, np.asarray(self.parents, dtype=np.int64)[joints]))
        return tuple(levels)

    def subset(self, count: int) -> "Skeleton":
        """The first ``count`` joints (e.g. 22 for HumanML3D); they must form a closed tree."""
        if np.any(self.parents[:count] >= count):
            raise ValueError("joint subset is not closed under parents")
        return Skeleton(self.names[:count], self.parents[:count].copy(), self.offsets[:count].copy())


# left/right pairs of SMPL joints, for mirroring and for per-side metrics
SMPL_MIRROR = (0, 2, 1, 3, 5, 4, 6, 8, 7, 9, 11, 10, 12, 14, 13, 15, 17, 16, 19, 18, 21, 20, 23, 22)
LEFT_ANKLE, RIGHT_ANKLE, LEFT_FOOT, RIGHT_FOOT = 7, 8, 10, 11


@lru_cache(maxsize=1)
def smpl_skeleton() -> Skeleton:
    """The SMPL neutral mean-shape skeleton (24 joints) from the bundled table, in Z-up metres."""
    from morph_warp.assets import asset_path

    table = json.loads(asset_path("smpl_neutral_skeleton.json").read_text())
    offsets = yup_to_zup(np.asarray(table["offsets_m"], dtype=np.float64))
    parents = np.asarray(table["parents"], dtype=np.int64)
    parents.setflags(write=False)
    offsets.setflags(write=False)
    return Skeleton(tuple(table["names"]), parents, offsets)
