"""The reference's later poses in the observation (``sim.env.EnvConfig.lookahead_steps``).

The imitation observation (``kernels/imitation.py``) shows the policy the reference of the next policy frame only, so
a reference that starts to move abruptly is seen one frame (1/30 s) before the humanoid is behind it: the clean walks
and the shared clips lose their error, or fall, in their first second (benchmarks/RESULTS.md). With lookahead steps
k_1..k_K (policy frames after the current frame l, each >= 2) the observation gets, after its imitation columns,

  for j in 1..K:  ref_pos  B x 3  reference position of frame min(l + k_j, clip's last) minus the simulated root
                                   position (heading frame of the simulated root, metres)

laid out as column ``first_col + (j * B + b) * 3`` for body b (j counted from 0). Layout of the inputs as in
``kernels/imitation.py``: body_q (N*B,) transforms, ref_pos (F*B,) vec3, frame and clip_last (N,) int32.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from morph_warp.kernels.imitation import heading_inverse, heading_inverse_numpy, write_vec3
from morph_warp.motion import quat

VALUES_PER_BODY = 3


def lookahead_size(body_count: int, step_count: int) -> int:
    """Observation columns of ``step_count`` lookahead frames of ``body_count`` bodies."""
    return int(step_count) * int(body_count) * VALUES_PER_BODY


@wp.kernel
def lookahead_observation_kernel(
    body_q: wp.array[wp.transform],
    ref_pos: wp.array[wp.vec3],
    frame: wp.array[wp.int32],
    clip_last: wp.array[wp.int32],
    steps: wp.array[wp.int32],
    body_count: int,
    first_col: int,
    # outputs
    obs: wp.array2d[float],
):
    w, j = wp.tid()
    B = body_count
    root = body_q[w * B]
    root_p = wp.transform_get_translation(root)
    hinv = heading_inverse(wp.transform_get_rotation(root))
    f = wp.min(frame[w] + steps[j], clip_last[w])
    for b in range(B):
        write_vec3(obs, w, first_col + (j * B + b) * 3, wp.quat_rotate(hinv, ref_pos[f * B + b] - root_p))


def launch_lookahead(body_q, ref_pos, frame, clip_last, steps, body_count: int, first_col: int, obs, device=None):
    """Write the lookahead columns ``first_col ..`` of ``obs`` (N, >= first_col + lookahead_size(B, K)) float32 for
    all worlds; ``steps`` (K,) int32 the lookahead steps (K >= 1)."""
    n, k = frame.shape[0], steps.shape[0]
    if body_q.shape != (n * body_count,) or obs.shape[0] != n or obs.shape[1] < first_col + lookahead_size(body_count, k):
        raise ValueError(f"lookahead: body_q {body_q.shape}, obs {obs.shape} do not fit {n} worlds of {body_count} bodies "
                         f"and {k} steps from column {first_col}")
    wp.launch(lookahead_observation_kernel, dim=(n, k),
              inputs=[body_q, ref_pos, frame, clip_last, steps, body_count, first_col], outputs=[obs], device=device)


def lookahead_numpy(body_q, ref_pos, frame, clip_last, steps, B: int) -> np.ndarray:
    """numpy twin of ``lookahead_observation_kernel``: the (N, lookahead_size(B, K)) float64 columns it writes
    (body_q (N*B, 7) flat transforms, ref_pos (F*B, 3))."""
    n = frame.shape[0]
    X = np.asarray(body_q, np.float64).reshape(n, B, 7)
    root_p, root_q = X[:, 0, :3], X[:, 0, 3:]
    hinv = heading_inverse_numpy(root_q)[:, None, None]
    rpos = np.asarray(ref_pos, np.float64).reshape(-1, B, 3)
    f = np.minimum(frame[:, None] + np.asarray(steps)[None, :], clip_last[:, None])  # (N, K)
    rel = quat.rotate(hinv, rpos[f] - root_p[:, None, None])  # (N, K, B, 3)
    return rel.reshape(n, -1)
