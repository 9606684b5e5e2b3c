"""Per-frame mean joint position error (one thread per frame).

For two joint sets a, b of shape (T, J, 3) (world metres), frame t's error is the mean over the J
joints of the Euclidean distance |a[t, j] - b[t, j]|, in metres. Which joints to compare (22 or
24) is the caller's choice: pass the arrays already sliced.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from morph_warp.kernels.runtime import check_warp_array, float_array, warp_device


@wp.kernel
def mpjpe_kernel(
    a: wp.array2d(dtype=wp.vec3),
    b: wp.array2d(dtype=wp.vec3),
    # outputs
    error: wp.array(dtype=wp.float32),
):
    t = wp.tid()
    total = float(0.0)
    joints = a.shape[1]
    for j in range(joints):
        total += wp.length(a[t, j] - b[t, j])
    error[t] = total / float(wp.max(joints, 1))


def mpjpe_warp(a: wp.array, b: wp.array, error: wp.array | None = None) -> wp.array:
    """Per-row MPJPE for joint arrays already on one device.

    Args:
        a, b: (F, J) wp.vec3 joint positions, metres (F frames or simulated worlds).
        error: optional (F,) float32 output to fill.

    Returns:
        (F,) float32 mean joint position error per row, metres.
    """
    check_warp_array("a", a, wp.vec3, 2)
    check_warp_array("b", b, wp.vec3, 2)
    if a.shape != b.shape:
        raise ValueError(f"a and b must have the same shape, got {a.shape} and {b.shape}")
    if a.device != b.device:
        raise ValueError(f"a and b must be on one device, got {a.device} and {b.device}")
    if error is None:
        error = wp.empty(a.shape[0], dtype=wp.float32, device=a.device)
    check_warp_array("error", error, wp.float32, 1)
    if error.shape[0] != a.shape[0]:
        raise ValueError(f"error must have {a.shape[0]} entries, got {error.shape[0]}")
    wp.launch(mpjpe_kernel, dim=a.shape[0], inputs=[a, b], outputs=[error], device=a.device)
    return error


def mpjpe_per_frame(a, b, device="cpu") -> np.ndarray:
    """Per-frame MPJPE, computed with Warp.

    Args:
        a, b: (T, J, 3) joint positions, world metres, same shape.
        device: Warp device ("cpu", "cuda:0", None for Warp's default).

    Returns:
        (T,) float32 mean joint position error per frame, metres.
    """
    a32 = float_array("a", a, (3,), 3)
    b32 = float_array("b", b, (3,), 3)
    if a32.shape != b32.shape:
        raise ValueError(f"a and b must have the same shape, got {a32.shape} and {b32.shape}")
    dev = warp_device(device)
    return mpjpe_warp(wp.array(a32, dtype=wp.vec3, device=dev), wp.array(b32, dtype=wp.vec3, device=dev)).numpy()


def mpjpe_per_frame_numpy(a, b) -> np.ndarray:
    """Numpy reference of :func:`mpjpe_per_frame` (float64)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape[1] == 0:
        return np.zeros(a.shape[0])
    return np.linalg.norm(a - b, axis=-1).mean(axis=-1)
