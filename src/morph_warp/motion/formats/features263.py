"""HumanML3D's 263-d motion features (T, 263), de-normalised, recovered to joint positions.

Per-frame layout (HumanML3D, 22 joints, Y-up metres, 20 fps):
- [0]       root angular velocity about +Y, as the change of the heading's *half* angle per frame
- [1:3]     root linear velocity in the XZ plane, in the heading frame of the next frame
- [3]       root (pelvis) height y
- [4:67]    joints 1..21 positions relative to the root's ground projection, in the heading frame
- [67:193]  6-D local joint rotations of joints 1..21 (unused here)
- [193:259] local joint velocities of all 22 joints (unused here)
- [259:263] foot contacts (unused here)

Recovery: the heading half-angle a_t is the running sum of [0] over frames before t (a_0 = 0),
the heading is the rotation of 2 a_t about +Y; the root's XZ path is the running sum of the
velocity of the previous frame rotated out of frame t's heading; its height is [3]. Joint
positions are the local positions rotated out of the heading and shifted by the root's XZ.
The result is converted to our Z-up frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from morph_warp.motion import quat
from morph_warp.motion.formats._common import check_array, check_fps, load_numeric_npy, source_dict
from morph_warp.motion.formats.humanml3d import joints_from_yup
from morph_warp.motion.motion import Motion

DEFAULT_FPS = 20.0
FEATURE_SIZE = 263
JOINT_COUNT = 22


def recover_joints(features: np.ndarray) -> np.ndarray:
    """Joint positions from HumanML3D 263-d features.

    Args:
        features: (T, 263) float, de-normalised (no Mean/Std scaling left).

    Returns:
        (T, 22, 3) float64 joint positions, Y-up metres (HumanML3D's frame).
    """
    f = np.asarray(features, dtype=np.float64)
    t = f.shape[0]
    half = np.zeros(t)
    half[1:] = np.cumsum(f[:-1, 0])
    # heading quaternions (x, y, z, w) = (0, sin a, 0, cos a): a rotation of 2a about +Y
    heading = np.zeros((t, 4))
    heading[:, 1] = np.sin(half)
    heading[:, 3] = np.cos(half)
    unheading = quat.conjugate(heading)
    velocity = np.zeros((t, 3))
    velocity[1:, [0, 2]] = f[:-1, 1:3]
    root = np.cumsum(quat.rotate(unheading, velocity), axis=0)
    root[:, 1] = f[:, 3]
    local = f[:, 4 : 4 + 3 * (JOINT_COUNT - 1)].reshape(t, JOINT_COUNT - 1, 3)
    joints = quat.rotate(unheading[:, None, :], local)
    joints[..., 0] += root[:, None, 0]
    joints[..., 2] += root[:, None, 2]
    return np.concatenate([root[:, None, :], joints], axis=1)


def read(path, fps: float | None = None) -> list[Motion]:
    """Read a HumanML3D 263-d feature ``.npy`` (T, 263) and recover its joints.

    Args:
        path: the file (float (T, 263), de-normalised).
        fps: frame rate (default 20, HumanML3D's).

    Returns:
        One Motion: joints (T, 22, 3) float32 Z-up metres, ``name`` the file stem, no rotations.
    """
    rate = check_fps(path, DEFAULT_FPS if fps is None else fps)
    features = check_array(path, load_numeric_npy(path), "features", (None, FEATURE_SIZE))
    joints = recover_joints(features)
    return [joints_from_yup(path, joints, rate, Path(path).stem, "", source_dict(path, "features263", rate))]
