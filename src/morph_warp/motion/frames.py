"""Coordinate-frame conversions at file boundaries.

Inside morph-warp the world is Z-up, right-handed, metres, floor at z = 0. HumanML3D, MDM, MoMask
and the SMPL template are Y-up (+Y up, +Z the character's forward, +X its left). Loading applies a
+90 degree rotation about X, (x, y, z) -> (x, -z, y); exporting applies the inverse. In our frame a
character in the SMPL rest pose therefore faces -Y with its left towards +X.
"""

from __future__ import annotations

import numpy as np

# quaternion (x, y, z, w) of the +90 degree rotation about X that takes Y-up data to Z-up
YUP_TO_ZUP_QUAT = np.array([np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)])


def yup_to_zup(p: np.ndarray) -> np.ndarray:
    """Points or vectors (..., 3) from Y-up to Z-up: (x, y, z) -> (x, -z, y)."""
    p = np.asarray(p)
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def zup_to_yup(p: np.ndarray) -> np.ndarray:
    """Points or vectors (..., 3) from Z-up back to Y-up: (x, y, z) -> (x, z, -y)."""
    p = np.asarray(p)
    return np.stack([p[..., 0], p[..., 2], -p[..., 1]], axis=-1)
