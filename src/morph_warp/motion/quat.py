"""Quaternion math on numpy arrays, (x, y, z, w) layout, batched over leading axes.

All functions accept arrays of shape (..., 4) (quaternions) and (..., 3) (vectors) and broadcast
over the leading axes. Quaternions are unit unless stated; results are float64 unless the inputs
are float32.
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-9


def identity(shape=()) -> np.ndarray:
    """Identity quaternions of the given leading shape -> (*shape, 4)."""
    q = np.zeros((*np.atleast_1d(shape), 4) if shape != () else (4,))
    q[..., 3] = 1.0
    return q


def normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4); a zero quaternion becomes the identity."""
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    out = np.where(n > _EPS, q / np.maximum(n, _EPS), identity(q.shape[:-1]))
    return out


def conjugate(q: np.ndarray) -> np.ndarray:
    """Conjugate (the inverse of a unit quaternion), (..., 4)."""
    q = np.asarray(q)
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b (apply b first, then a), (..., 4)."""
    a = np.asarray(a)
    b = np.asarray(b)
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of (..., 3) vectors (broadcasting), as ``np.cross`` but without its per-call axis handling,
    which dominated FK and IK on clip-sized arrays."""
    a = np.asarray(a)
    b = np.asarray(b)
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=-1)


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4) -> (..., 3)."""
    q = np.asarray(q)
    v = np.asarray(v)
    u = q[..., :3]
    w = q[..., 3:]
    t = 2.0 * cross(u, v)
    return v + w * t + cross(u, t)


def from_axis_angle(axis_angle: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3) (axis times angle in radians) -> unit quaternions (..., 4)."""
    aa = np.asarray(axis_angle, dtype=np.float64)
    angle = np.linalg.norm(aa, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(x/2)/x -> 1/2 as x -> 0
    k = np.where(angle > 1e-8, np.sin(half) / np.maximum(angle, 1e-12), 0.5 - angle**2 / 48.0)
    return np.concatenate([aa * k, np.cos(half)], axis=-1)


def to_axis_angle(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) -> rotation vectors (..., 3), angle in [0, pi]."""
    q = normalize(q)
    q = np.where(q[..., 3:] < 0, -q, q)
    s = np.linalg.norm(q[..., :3], axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., 3:])
    k = np.where(s > 1e-8, angle / np.maximum(s, 1e-12), 2.0)
    return q[..., :3] * k


def from_matrix(m: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4) (Shepperd's method)."""
    m = np.asarray(m, dtype=np.float64)
    shape = m.shape[:-2]
    m = m.reshape(-1, 3, 3)
    tr = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    q = np.empty((m.shape[0], 4))
    diag = np.stack([m[:, 0, 0], m[:, 1, 1], m[:, 2, 2], tr], axis=-1)
    case = np.argmax(diag, axis=-1)
    for c in range(4):
        i = case == c
        if not np.any(i):
            continue
        r = m[i]
        if c == 3:
            s = np.sqrt(1.0 + tr[i]) * 2.0
            q[i] = np.stack(
                [(r[:, 2, 1] - r[:, 1, 2]) / s, (r[:, 0, 2] - r[:, 2, 0]) / s, (r[:, 1, 0] - r[:, 0, 1]) / s, 0.25 * s],
                axis=-1,
            )
        else:
            a, b, cc = c, (c + 1) % 3, (c + 2) % 3
            s = np.sqrt(np.maximum(1.0 + r[:, a, a] - r[:, b, b] - r[:, cc, cc], 0.0)) * 2.0
            s = np.maximum(s, _EPS)
            qq = np.empty((r.shape[0], 4))
            qq[:, a] = 0.25 * s
            qq[:, b] = (r[:, b, a] + r[:, a, b]) / s
            qq[:, cc] = (r[:, cc, a] + r[:, a, cc]) / s
            qq[:, 3] = (r[:, cc, b] - r[:, b, cc]) / s
            q[i] = qq
    return normalize(q).reshape(*shape, 4)


def to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) -> rotation matrices (..., 3, 3)."""
    q = np.asarray(q, dtype=np.float64)
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=-2,
    )


def between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Shortest-arc rotation taking direction u (..., 3) to direction v (..., 3) -> (..., 4).

    Zero-length inputs give the identity; opposite directions give a half turn about an axis
    perpendicular to u.
    """
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    nu = np.linalg.norm(u, axis=-1, keepdims=True)
    nv = np.linalg.norm(v, axis=-1, keepdims=True)
    ok = (nu > _EPS) & (nv > _EPS)
    u = u / np.maximum(nu, _EPS)
    v = v / np.maximum(nv, _EPS)
    d = np.sum(u * v, axis=-1, keepdims=True)
    c = cross(u, v)
    q = np.concatenate([c, 1.0 + d], axis=-1)
    # antiparallel: any axis perpendicular to u
    anti = (1.0 + d) < 1e-7
    if np.any(anti):
        ref = np.where(np.abs(u[..., :1]) < 0.9, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
        perp = cross(u, ref)
        perp = perp / np.maximum(np.linalg.norm(perp, axis=-1, keepdims=True), _EPS)
        q = np.where(anti, np.concatenate([perp, np.zeros_like(d)], axis=-1), q)
    q = normalize(q)
    return np.where(ok, q, identity(q.shape[:-1]))


def slerp(a: np.ndarray, b: np.ndarray, t) -> np.ndarray:
    """Spherical linear interpolation from a to b (..., 4) at fraction t (broadcast to (...))."""
    a = normalize(a)
    b = normalize(b)
    t = np.asarray(t, dtype=np.float64)[..., None]
    d = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(d < 0, -b, b)
    d = np.abs(d)
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    s = np.sin(theta)
    small = s < 1e-6
    wa = np.where(small, 1.0 - t, np.sin((1.0 - t) * theta) / np.where(small, 1.0, s))
    wb = np.where(small, t, np.sin(t * theta) / np.where(small, 1.0, s))
    return normalize(wa * a + wb * b)


def angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Geodesic angle (radians, in [0, pi]) between unit quaternions a and b, (...)."""
    d = np.abs(np.sum(normalize(a) * normalize(b), axis=-1))
    return 2.0 * np.arccos(np.clip(d, 0.0, 1.0))


def random(shape, rng: np.random.Generator, max_angle: float = np.pi) -> np.ndarray:
    """Random unit quaternions (*shape, 4) with rotation angle uniform in [0, max_angle]."""
    shape = tuple(np.atleast_1d(shape))
    axis = rng.normal(size=(*shape, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    angle = rng.uniform(0.0, max_angle, size=(*shape, 1))
    return from_axis_angle(axis * angle)
