"""Per-frame lowest body height h_t and foot lowest points, fused in one kernel (one thread per frame).

The geometry is that of :mod:`morph_warp.motion.surface` (its numpy functions are the reference):
every shape is a box of half extents ``e`` swept by a sphere of radius ``r``; its lowest point has
the exact height ``c.z - sum_i |e_i u_i.z| - r`` and a horizontal position blended between tied
features within ``band`` metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from morph_warp.kernels.runtime import check_warp_array, float_array, warp_device
from morph_warp.motion.body_shapes import BodyShapes
from morph_warp.motion.surface import LOWEST_POINT_BAND_M, shape_extents, shape_lowest_points


@wp.func
def shape_lowest_point(centre: wp.vec3, rot: wp.quat, extents: wp.vec3, radius: float, band: float):
    """World lowest point (x, y, h) of a swept box with world centre ``centre`` and orientation ``rot``."""
    m = wp.quat_to_matrix(rot)
    x = centre[0]
    y = centre[1]
    h = centre[2] - radius
    for i in range(3):
        d = extents[i] * m[2, i]
        s = wp.clamp(d / band, -1.0, 1.0)
        x = x - s * extents[i] * m[0, i]
        y = y - s * extents[i] * m[1, i]
        h = h - wp.abs(d)
    return wp.vec3(x, y, h)


@wp.func
def posed_shape_lowest_point(
    body_x: wp.transform, shape_x: wp.transform, extents: wp.vec3, radius: float, band: float
):
    """Lowest point of a shape with body-frame pose ``shape_x`` on a body at world pose ``body_x``."""
    body = wp.transform(wp.transform_get_translation(body_x), wp.normalize(wp.transform_get_rotation(body_x)))
    world = wp.transform_multiply(body, shape_x)
    return shape_lowest_point(
        wp.transform_get_translation(world), wp.transform_get_rotation(world), extents, radius, band
    )


@wp.kernel
def shape_height_kernel(
    body_q: wp.array2d(dtype=wp.transform),
    shape_body: wp.array(dtype=wp.int32),
    shape_x: wp.array(dtype=wp.transform),
    shape_extents: wp.array(dtype=wp.vec3),
    shape_radius: wp.array(dtype=wp.float32),
    foot: wp.array(dtype=wp.int32),
    band: float,
    # outputs
    height: wp.array(dtype=wp.float32),
    foot_points: wp.array2d(dtype=wp.vec3),
):
    t = wp.tid()
    h = float(1.0e30)
    for s in range(shape_body.shape[0]):
        p = posed_shape_lowest_point(body_q[t, shape_body[s]], shape_x[s], shape_extents[s], shape_radius[s], band)
        h = wp.min(h, p[2])
    height[t] = h
    for k in range(foot.shape[0]):
        s = foot[k]
        foot_points[t, k] = posed_shape_lowest_point(
            body_q[t, shape_body[s]], shape_x[s], shape_extents[s], shape_radius[s], band
        )


@dataclass(frozen=True)
class WarpShapes:
    """A :class:`BodyShapes` table on a Warp device, as ``shape_height_kernel`` reads it.

    Attributes:
        body: (S,) int32 body index of each shape.
        local: (S,) wp.transform shape pose in its body frame (metres, xyzw).
        extents: (S,) wp.vec3 box half extents along the shape axes, metres.
        radius: (S,) float32 sweep radius, metres.
        foot: (4,) int32 shape indices of left foot, left toe, right foot, right toe.
        body_count_min: the smallest body count a transform array must have (max body index + 1).
    """

    body: wp.array
    local: wp.array
    extents: wp.array
    radius: wp.array
    foot: wp.array
    body_count_min: int

    @property
    def count(self) -> int:
        return int(self.body.shape[0])


def warp_shapes(shapes: BodyShapes, device=None) -> WarpShapes:
    """Copy a shape table to ``device`` (see :func:`morph_warp.kernels.runtime.warp_device`).

    Raises:
        ValueError: if the table is empty, malformed, or its foot indices are out of range.
    """
    dev = warp_device(device)
    s = shapes.count
    if s == 0:
        raise ValueError("the shape table is empty")
    pos = float_array("shapes.pos", shapes.pos, (s, 3), 2)
    rot = float_array("shapes.quat", shapes.quat, (s, 4), 2)
    rot = rot / np.linalg.norm(rot, axis=-1, keepdims=True)
    float_array("shapes.size", shapes.size, (s, 3), 2)
    extents, radius = shape_extents(shapes)
    body = np.asarray(shapes.body)
    if body.shape != (s,) or body.min() < 0:
        raise ValueError(f"shapes.body must be (S,) non-negative body indices, got {body}")
    foot = np.asarray(shapes.foot)
    if foot.ndim != 1 or foot.min() < 0 or foot.max() >= s:
        raise ValueError(f"shapes.foot must index the {s} shapes, got {foot}")
    local = np.concatenate([pos, rot], axis=-1).astype(np.float32)
    return WarpShapes(
        body=wp.array(body.astype(np.int32), dtype=wp.int32, device=dev),
        local=wp.array(local, dtype=wp.transform, device=dev),
        extents=wp.array(extents.astype(np.float32), dtype=wp.vec3, device=dev),
        radius=wp.array(radius.astype(np.float32), dtype=wp.float32, device=dev),
        foot=wp.array(foot.astype(np.int32), dtype=wp.int32, device=dev),
        body_count_min=int(body.max()) + 1,
    )


def shape_height_warp(
    table: WarpShapes,
    body_q: wp.array,
    band: float = LOWEST_POINT_BAND_M,
    height: wp.array | None = None,
    foot_points: wp.array | None = None,
) -> tuple[wp.array, wp.array]:
    """h_t and the foot lowest points for F poses already on a device.

    Args:
        table: the shape table on ``body_q.device`` (:func:`warp_shapes`).
        body_q: (F, B) wp.transform body frames in the world (Z-up metres, xyzw), e.g. one row per
            frame or per simulated world (``state.body_q.reshape((worlds, B))``).
        band: horizontal blending band of the lowest point, metres (> 0).
        height: optional (F,) float32 output to fill.
        foot_points: optional (F, 4) wp.vec3 output to fill.

    Returns:
        height: (F,) float32 lowest height of all shapes, metres above z = 0.
        foot_points: (F, 4) wp.vec3 lowest points (x, y, h) of the foot shapes, world metres.
    """
    check_warp_array("body_q", body_q, wp.transform, 2)
    if body_q.shape[1] < table.body_count_min:
        raise ValueError(f"body_q has {body_q.shape[1]} bodies; the shapes need {table.body_count_min}")
    if not band > 0:
        raise ValueError(f"band must be > 0, got {band}")
    frames = body_q.shape[0]
    dev = body_q.device
    if height is None:
        height = wp.empty(frames, dtype=wp.float32, device=dev)
    if foot_points is None:
        foot_points = wp.empty((frames, table.foot.shape[0]), dtype=wp.vec3, device=dev)
    check_warp_array("height", height, wp.float32, 1)
    check_warp_array("foot_points", foot_points, wp.vec3, 2)
    if height.shape[0] != frames or foot_points.shape != (frames, table.foot.shape[0]):
        raise ValueError(f"outputs must be ({frames},) and ({frames}, {table.foot.shape[0]}) for {frames} poses")
    wp.launch(
        shape_height_kernel,
        dim=frames,
        inputs=[body_q, table.body, table.local, table.extents, table.radius, table.foot, float(band)],
        outputs=[height, foot_points],
        device=dev,
    )
    return height, foot_points


def shape_height(
    shapes: BodyShapes, body_transforms, device="cpu", band: float = LOWEST_POINT_BAND_M
) -> tuple[np.ndarray, np.ndarray]:
    """h_t and the foot lowest points of a posed clip, computed with Warp.

    Args:
        shapes: the shape table (S shapes, ``shapes.foot`` the 4 foot/toe shapes).
        body_transforms: (T, B, 7) body frames (px, py, pz, qx, qy, qz, qw), world Z-up metres.
        device: Warp device ("cpu", "cuda:0", None for Warp's default).
        band: horizontal blending band of the lowest point, metres (> 0).

    Returns:
        height: (T,) float32 lowest height of all shapes per frame, metres above z = 0.
        foot_points: (T, 4, 3) float32 lowest points (x, y, h) of the foot shapes, world metres.
    """
    bt = float_array("body_transforms", body_transforms, (7,), 3)
    table = warp_shapes(shapes, device)
    if bt.shape[1] < table.body_count_min:
        raise ValueError(f"body_transforms has {bt.shape[1]} bodies; the shapes need {table.body_count_min}")
    body_q = wp.array(bt, dtype=wp.transform, device=table.body.device)
    height, foot_points = shape_height_warp(table, body_q, band)
    return height.numpy(), foot_points.numpy()


def shape_height_numpy(
    shapes: BodyShapes, body_transforms, band: float = LOWEST_POINT_BAND_M
) -> tuple[np.ndarray, np.ndarray]:
    """Numpy reference of :func:`shape_height` (float64), from :mod:`morph_warp.motion.surface`."""
    points = shape_lowest_points(shapes, body_transforms, band)
    return points[..., 2].min(axis=-1), points[:, np.asarray(shapes.foot)]


__all__ = [
    "WarpShapes",
    "shape_height",
    "shape_height_numpy",
    "shape_height_warp",
    "shape_height_kernel",
    "warp_shapes",
]
