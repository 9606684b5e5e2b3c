"""Lowest points of the humanoid's collision shapes posed by body transforms (numpy reference).

Every shape of a :class:`~morph_warp.motion.body_shapes.BodyShapes` table is treated as a box of
half extents ``e`` (one per shape axis) swept by a sphere of radius ``r`` (a Minkowski sum):

- sphere: ``e = (0, 0, 0)``, ``r = radius``;
- capsule: ``e = (0, 0, half_length)`` (segment along the shape's local z), ``r = radius``;
- box: ``e = (hx, hy, hz)``, ``r = 0``.

With the shape's world centre ``c`` and world axes ``u_0, u_1, u_2`` (columns of its world
rotation), the axis offsets ``d_i = e_i * u_i.z`` give the **exact** height of the lowest point::

    h = c.z - sum_i |d_i| - r

Its horizontal position is ``c.xy - sum_i s_i * e_i * u_i.xy`` with ``s_i = clip(d_i / band, -1, 1)``
and ``band = LOWEST_POINT_BAND_M`` (5 mm): when an axis end drops more than ``band`` below the
centre the point sits on the lower face / end cap (exactly the lowest corner or cap point), and
when the shape lies within ``band`` of flat along that axis the point slides continuously towards
the centre of the tied face or edge (the middle of a flat foot box, the middle of a horizontal
capsule). This keeps the point from jumping between the corners of a flat foot (which would
count as foot skating) while the height stays exact. The returned point is ``(x, y, h)``.

These are the numpy references of ``morph_warp.kernels.shape_height`` and are used by the motion
layer's preprocessing (shift a clip so that its lowest body point touches the floor).
"""

from __future__ import annotations

import numpy as np

from morph_warp.motion import quat
from morph_warp.motion.body_shapes import BOX, CAPSULE, SPHERE, BodyShapes

# horizontal blending band of the lowest point between tied features, metres
LOWEST_POINT_BAND_M = 0.005


def shape_extents(shapes: BodyShapes) -> tuple[np.ndarray, np.ndarray]:
    """Box half extents and sweep radius of every shape, the form all lowest-point code uses.

    Returns:
        extents: (S, 3) float64 half extents along the shape's local axes, metres.
        radius: (S,) float64 sweep radius, metres.
    """
    kind = np.asarray(shapes.kind)
    size = np.asarray(shapes.size, dtype=np.float64)
    extents = np.zeros((shapes.count, 3))
    radius = np.zeros(shapes.count)
    sphere = kind == SPHERE
    capsule = kind == CAPSULE
    box = kind == BOX
    if not np.all(sphere | capsule | box):
        raise ValueError(f"unknown shape kind in {np.unique(kind)}; expected SPHERE, CAPSULE or BOX")
    radius[sphere | capsule] = size[sphere | capsule, 0]
    extents[capsule, 2] = size[capsule, 1]
    extents[box] = size[box]
    return extents, radius


def validate_body_transforms(shapes: BodyShapes, body_transforms: np.ndarray) -> np.ndarray:
    """Check ``body_transforms`` against ``shapes`` and return it as float64 (T, B, 7).

    Raises:
        ValueError: if the array is not (T, B, 7) or a shape refers to a body index >= B.
    """
    bt = np.asarray(body_transforms, dtype=np.float64)
    if bt.ndim != 3 or bt.shape[-1] != 7:
        raise ValueError(f"body_transforms must be (T, B, 7) (px, py, pz, qx, qy, qz, qw), got {bt.shape}")
    body = np.asarray(shapes.body)
    if shapes.count and (body.min() < 0 or body.max() >= bt.shape[1]):
        raise ValueError(f"shape body indices span [{body.min()}, {body.max()}] but there are {bt.shape[1]} bodies")
    return bt


def shape_world_poses(shapes: BodyShapes, body_transforms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World centre and orientation of every shape.

    Args:
        shapes: the shape table (S shapes).
        body_transforms: (T, B, 7) body frames in the world, (px, py, pz, qx, qy, qz, qw), Z-up
            metres; quaternions are normalised here.

    Returns:
        centres: (T, S, 3) float64 world shape centres, metres.
        rotations: (T, S, 4) float64 world shape orientations (x, y, z, w).
    """
    bt = validate_body_transforms(shapes, body_transforms)
    body_p = bt[:, shapes.body, :3]
    body_q = quat.normalize(bt[:, shapes.body, 3:])
    centres = body_p + quat.rotate(body_q, np.asarray(shapes.pos, dtype=np.float64))
    rotations = quat.multiply(body_q, np.asarray(shapes.quat, dtype=np.float64))
    return centres, rotations


def shape_lowest_points(
    shapes: BodyShapes, body_transforms: np.ndarray, band: float = LOWEST_POINT_BAND_M
) -> np.ndarray:
    """The lowest point of every shape in every frame.

    Args:
        shapes: the shape table (S shapes).
        body_transforms: (T, B, 7) body frames in the world, (px, py, pz, qx, qy, qz, qw), Z-up metres.
        band: horizontal blending band in metres (see the module docstring); must be > 0.

    Returns:
        (T, S, 3) float64 world points (x, y, h), Z-up metres; h is the exact height of the
        shape's lowest point above the floor z = 0 (negative below it).
    """
    if not band > 0:
        raise ValueError(f"band must be > 0, got {band}")
    centres, rotations = shape_world_poses(shapes, body_transforms)
    extents, radius = shape_extents(shapes)
    axes = quat.to_matrix(rotations)  # (T, S, 3, 3); column i is the world direction of local axis i
    d = extents * axes[..., 2, :]  # (T, S, 3) height of each +face centre above the shape centre
    s = np.clip(d / band, -1.0, 1.0)
    xy = centres[..., :2] - np.einsum("tsi,tsji->tsj", s * extents, axes[..., :2, :])
    h = centres[..., 2] - np.abs(d).sum(axis=-1) - radius
    return np.concatenate([xy, h[..., None]], axis=-1)


def lowest_height(shapes: BodyShapes, body_transforms: np.ndarray) -> np.ndarray:
    """h_t: the height of the lowest point of all shapes in each frame.

    Args:
        shapes: the shape table (S >= 1 shapes).
        body_transforms: (T, B, 7) body frames in the world, (px, py, pz, qx, qy, qz, qw), Z-up metres.

    Returns:
        (T,) float64 heights above the floor z = 0, metres (negative: below the floor).
    """
    if shapes.count == 0:
        raise ValueError("the shape table is empty")
    return shape_lowest_points(shapes, body_transforms)[..., 2].min(axis=-1)


def foot_lowest_points(shapes: BodyShapes, body_transforms: np.ndarray) -> np.ndarray:
    """The lowest points of the four foot/toe shapes ``shapes.foot`` (left foot, left toe, right
    foot, right toe) in each frame -> (T, 4, 3) float64 world points (x, y, h), Z-up metres."""
    return shape_lowest_points(shapes, body_transforms)[:, np.asarray(shapes.foot)]
