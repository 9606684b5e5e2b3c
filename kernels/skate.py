"""Foot skating per frame transition (one thread per transition t -> t+1).

For K foot surface points p[t, k] = (x, y, h) (world Z-up metres, h the height above the floor),
the skate of transition t is the mean, over the points with h <= eps in both frame t and frame t+1,
of the horizontal displacement |p[t+1, k].xy - p[t, k].xy|; it is 0 when no point qualifies.
Units: metres per frame.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from morph_warp.kernels.runtime import check_warp_array, float_array, warp_device

CONTACT_EPS_M = 0.005


@wp.func
def horizontal_distance(a: wp.vec3, b: wp.vec3):
    dx = b[0] - a[0]
    dy = b[1] - a[1]
    return wp.sqrt(dx * dx + dy * dy)


@wp.kernel
def skate_kernel(
    points: wp.array2d(dtype=wp.vec3),
    eps: float,
    # outputs
    skate: wp.array(dtype=wp.float32),
):
    t = wp.tid()
    total = float(0.0)
    count = int(0)
    for k in range(points.shape[1]):
        a = points[t, k]
        b = points[t + 1, k]
        if a[2] <= eps and b[2] <= eps:
            total += horizontal_distance(a, b)
            count += 1
    if count > 0:
        skate[t] = total / float(count)
    else:
        skate[t] = 0.0


def skate_warp(points: wp.array, eps: float = CONTACT_EPS_M, skate: wp.array | None = None) -> wp.array:
    """Skate of every transition for points already on a device.

    Args:
        points: (T, K) wp.vec3 foot surface points (x, y, h), world Z-up metres.
        eps: contact threshold on h, metres.
        skate: optional (max(T - 1, 0),) float32 output to fill.

    Returns:
        (max(T - 1, 0),) float32 skate per transition, metres per frame.
    """
    check_warp_array("points", points, wp.vec3, 2)
    transitions = max(points.shape[0] - 1, 0)
    if skate is None:
        skate = wp.empty(transitions, dtype=wp.float32, device=points.device)
    check_warp_array("skate", skate, wp.float32, 1)
    if skate.shape[0] != transitions:
        raise ValueError(f"skate must have {transitions} entries, got {skate.shape[0]}")
    wp.launch(skate_kernel, dim=transitions, inputs=[points, float(eps)], outputs=[skate], device=points.device)
    return skate


def skate_per_transition(points, eps: float = CONTACT_EPS_M, device="cpu") -> np.ndarray:
    """Skate of every transition t -> t+1, computed with Warp.

    Args:
        points: (T, K, 3) foot surface points (x, y, h), world Z-up metres.
        eps: contact threshold on h, metres.
        device: Warp device ("cpu", "cuda:0", None for Warp's default).

    Returns:
        (max(T - 1, 0),) float32 skate per transition, metres per frame.
    """
    pts = float_array("points", points, (3,), 3)
    arr = wp.array(pts, dtype=wp.vec3, device=warp_device(device))
    return skate_warp(arr, eps).numpy()


def contact_mean_step(displacement, contact) -> np.ndarray:
    """Per transition, the mean horizontal length of the displacements of the points in contact (0 where none is).

    Args:
        displacement: (T-1, K, 3) point displacements over each transition, metres (only x, y are used).
        contact: (T-1, K) bool, the points that count (in contact at both ends of the transition).

    Returns:
        (T-1,) float64 metres per transition.
    """
    step = np.linalg.norm(np.asarray(displacement, dtype=np.float64)[..., :2], axis=-1)
    count = contact.sum(axis=-1)
    total = np.where(contact, step, 0.0).sum(axis=-1)
    return np.where(count > 0, total / np.maximum(count, 1), 0.0)


def skate_per_transition_numpy(points, eps: float = CONTACT_EPS_M) -> np.ndarray:
    """Numpy reference of :func:`skate_per_transition` (float64)."""
    p = np.asarray(points, dtype=np.float64)
    if p.shape[0] < 2:
        return np.zeros(0)
    contact = (p[:-1, :, 2] <= eps) & (p[1:, :, 2] <= eps)
    return contact_mean_step(p[1:] - p[:-1], contact)
