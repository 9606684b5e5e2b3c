"""Pose features shared by the simulator's observation and the Motion VAE prior.

The prior compares consecutive-step differences of the simulated motion with those of the reference
motions; both must use the same features. They are the observation's simulated-body blocks
(``morph_warp.kernels.imitation``): per body the orientation (6-D, first two matrix columns) and the
position relative to the root, both in the root's heading frame — B x 9 values, translation- and
yaw-invariant.
"""

from __future__ import annotations

import numpy as np

from morph_warp.kernels.imitation import heading_inverse_numpy, rot6_numpy
from morph_warp.motion import quat
from morph_warp.sim.reference import ReferenceClips


def pose_feature_slice(body_count: int) -> slice:
    """Columns of the observation holding [sim_rot (B x 6), sim_pos (B x 3)]."""
    return slice(1 + 24 * body_count, 1 + 33 * body_count)


def pose_features_numpy(body_pos: np.ndarray, body_rot: np.ndarray) -> np.ndarray:
    """(T, B*9) pose features of body positions (T, B, 3) and orientations (T, B, 4), as in the observation."""
    p = np.asarray(body_pos, np.float64)
    q = np.asarray(body_rot, np.float64)
    hinv = heading_inverse_numpy(q[:, 0])[:, None]
    rot6 = rot6_numpy(quat.multiply(np.broadcast_to(hinv, q.shape), q))
    pos = quat.rotate(np.broadcast_to(hinv, q.shape), p - p[:, :1])
    t = p.shape[0]
    return np.concatenate([rot6.reshape(t, -1), pos.reshape(t, -1)], -1).astype(np.float32)


def reference_feature_deltas(reference: ReferenceClips) -> np.ndarray:
    """(M, B*9) differences of pose features between consecutive frames within each clip (M = F - C)."""
    feats = pose_features_numpy(reference.body_pos, reference.body_rot)
    out = []
    for s, n in zip(reference.clip_start, reference.clip_length):
        f = feats[s : s + n]
        out.append(f[1:] - f[:-1])
    return np.concatenate(out, 0)
