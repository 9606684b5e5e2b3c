"""Collision shapes of the simulated humanoid, as a table shared by the MJCF generator and the metrics.

Each shape is rigidly attached to one body (one body per SMPL joint). Shape frames are given in the
body frame; a body frame sits at its joint, aligned with the world axes in the rest pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
