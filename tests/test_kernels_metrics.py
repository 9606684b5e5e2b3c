"""Warp metric kernels against their numpy references, and the references against geometry."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import warp as wp

from morph_warp.kernels.mpjpe import mpjpe_per_frame, mpjpe_per_frame_numpy, mpjpe_warp
from morph_warp.kernels.runtime import warp_device
from morph_warp.kernels.shape_height import shape_height, shape_height_numpy, shape_height_warp, warp_shapes
from morph_warp.kernels.skate import skate_per_transition, skate_per_transition_numpy, skate_warp
from morph_warp.motion import quat
from morph_warp.motion.body_shapes import BOX, CAPSULE, SPHERE, BodyShapes
from morph_warp.motion.surface import (
    LOWEST_POINT_BAND_M,
    foot_lowest_points,
    lowest_height,
    shape_lowest_points,
    shape_world_poses,
)

BODIES = 24


def random_shapes(rng: np.random.Generator, count: int = 15) -> BodyShapes:
    return BodyShapes(
        body=rng.integers(0, BODIES, count).astype(np.int32),
        kind=(np.arange(count) % 3).astype(np.int32),
        pos=rng.normal(scale=0.1, size=(count, 3)),
        quat=quat.random((count,), rng),
        size=rng.uniform(0.01, 0.2, size=(count, 3)),
        foot=rng.choice(count, 4, replace=False).astype(np.int32),
        names=tuple(f"shape{i}" for i in range(count)),
    )


def random_transforms(rng: np.random.Generator, frames: int) -> np.ndarray:
    return np.concatenate([rng.normal(size=(frames, BODIES, 3)), quat.random((frames, BODIES), rng)], axis=-1)


def one_shape(kind: int, size, q=(0.0, 0.0, 0.0, 1.0), pos=(0.0, 0.0, 0.0)) -> BodyShapes:
    return BodyShapes(
        body=np.zeros(1, np.int32),
        kind=np.array([kind], np.int32),
        pos=np.array([pos], float),
        quat=np.array([q], float),
        size=np.array([size], float),
        foot=np.zeros(4, np.int32),
        names=("s",),
    )


def at(p, q=(0.0, 0.0, 0.0, 1.0)) -> np.ndarray:
    """(1, 1, 7) body transform of one body."""
    return np.array([[list(p) + list(q)]], float)


@pytest.fixture(scope="module")
def rng():
    return np.random.default_rng(7)


# --- numpy reference against direct geometry -------------------------------------------------


def test_sphere_lowest_point_is_centre_minus_radius():
    pts = shape_lowest_points(one_shape(SPHERE, (0.1, 0, 0), pos=(0.0, 0.0, 0.3)), at((1.0, 2.0, 0.5)))
    np.testing.assert_allclose(pts[0, 0], [1.0, 2.0, 0.7])


def test_capsule_lowest_point_is_lower_cap():
    # segment along local z, tilted 60 degrees about x: ends at c +- hl * (0, -sin, cos)
    q = quat.from_axis_angle(np.array([np.pi / 3, 0.0, 0.0]))
    pts = shape_lowest_points(one_shape(CAPSULE, (0.05, 0.2, 0), q=q), at((0.0, 0.0, 1.0)))
    lower_end = np.array([0.0, 0.2 * np.sin(np.pi / 3), 1.0 - 0.2 * np.cos(np.pi / 3)])
    np.testing.assert_allclose(pts[0, 0], lower_end - [0.0, 0.0, 0.05], atol=1e-12)


def test_flat_box_point_is_bottom_face_centre_and_height_exact():
    pts = shape_lowest_points(one_shape(BOX, (0.05, 0.1, 0.03), pos=(0.0, -0.05, 0.0)), at((0.3, 0.4, 0.1)))
    np.testing.assert_allclose(pts[0, 0], [0.3, 0.35, 0.07], atol=1e-12)


def box_corners(centre, rot, half):
    signs = np.array(list(itertools.product((-1, 1), repeat=3)), float)
    return centre + quat.rotate(rot, signs * half)


def test_box_height_is_lowest_corner_and_point_is_that_corner_when_no_tie(rng):
    checked = 0
    for _ in range(200):
        half = rng.uniform(0.02, 0.2, 3)
        shapes = one_shape(BOX, half, q=quat.random((), rng), pos=rng.normal(scale=0.1, size=3))
        bt = at(rng.normal(size=3), quat.random((), rng))
        centres, rots = shape_world_poses(shapes, bt)
        corners = box_corners(centres[0, 0], rots[0, 0], half)
        point = shape_lowest_points(shapes, bt)[0, 0]
        assert point[2] == pytest.approx(corners[:, 2].min(), abs=1e-12)
        axes_z = quat.to_matrix(rots[0, 0])[2]
        if np.all(np.abs(half * axes_z) >= LOWEST_POINT_BAND_M):
            np.testing.assert_allclose(point, corners[np.argmin(corners[:, 2])], atol=1e-12)
            checked += 1
    assert checked > 150


def test_capsule_height_matches_dense_sampling(rng):
    for _ in range(20):
        r, hl = rng.uniform(0.02, 0.1), rng.uniform(0.05, 0.3)
        shapes = one_shape(CAPSULE, (r, hl, 0), q=quat.random((), rng))
        bt = at(rng.normal(size=3), quat.random((), rng))
        centres, rots = shape_world_poses(shapes, bt)
        axis = quat.rotate(rots[0, 0], np.array([0.0, 0.0, 1.0]))
        s = np.linspace(-hl, hl, 2001)
        sampled = (centres[0, 0, 2] + s * axis[2]).min() - r
        assert lowest_height(shapes, bt)[0] == pytest.approx(sampled, abs=1e-9)


def test_lowest_point_moves_continuously_through_a_tie():
    # a foot-sized box rocking through flat: its point slides from one edge to the other smoothly
    shapes = one_shape(BOX, (0.05, 0.1, 0.03))
    angles = np.linspace(-0.2, 0.2, 801)
    bt = np.concatenate([np.zeros((angles.size, 1, 3)), quat.from_axis_angle(np.stack(
        [angles, 0 * angles, 0 * angles], -1))[:, None]], -1)
    pts = shape_lowest_points(shapes, bt)[:, 0]
    step = np.linalg.norm(np.diff(pts[:, :2], axis=0), axis=-1)
    assert step.max() < 0.005  # a jump between edges would be 0.2 m
    assert pts[0, 1] == pytest.approx(-pts[-1, 1]) and abs(pts[0, 1]) > 0.09


def test_surface_rejects_bad_transforms(rng):
    shapes = random_shapes(rng)
    with pytest.raises(ValueError, match=r"\(T, B, 7\)"):
        lowest_height(shapes, np.zeros((3, BODIES, 6)))
    with pytest.raises(ValueError, match="bodies"):
        lowest_height(shapes, random_transforms(rng, 2)[:, :3])


# --- shape_height kernel ---------------------------------------------------------------------


def test_shape_height_matches_numpy_on_random_tables(rng):
    for _ in range(3):
        shapes = random_shapes(rng)
        bt = random_transforms(rng, 40)
        h, feet = shape_height(shapes, bt, device="cpu")
        h_ref, feet_ref = shape_height_numpy(shapes, bt)
        assert h.shape == (40,) and feet.shape == (40, 4, 3)
        np.testing.assert_allclose(h, h_ref, atol=2e-5)
        np.testing.assert_allclose(feet, feet_ref, atol=2e-5)
        np.testing.assert_allclose(feet_ref, foot_lowest_points(shapes, bt))


def test_shape_height_matches_numpy_on_flat_ties(rng):
    # identity shape and body rotations plus small tilts: the blended band is exercised
    shapes = random_shapes(rng)
    shapes = BodyShapes(shapes.body, shapes.kind, shapes.pos, np.tile([0.0, 0, 0, 1], (shapes.count, 1)),
                        shapes.size, shapes.foot, shapes.names)
    bt = random_transforms(rng, 30)
    bt[..., 3:] = quat.from_axis_angle(rng.normal(scale=0.02, size=(30, BODIES, 3)))
    h, feet = shape_height(shapes, bt)
    h_ref, feet_ref = shape_height_numpy(shapes, bt)
    np.testing.assert_allclose(h, h_ref, atol=2e-5)
    np.testing.assert_allclose(feet, feet_ref, atol=1e-4)


def test_shape_height_warp_variant_fills_given_outputs(rng):
    shapes = random_shapes(rng)
    bt = random_transforms(rng, 12)
    table = warp_shapes(shapes, "cpu")
    height = wp.zeros(12, dtype=wp.float32, device="cpu")
    feet = wp.zeros((12, 4), dtype=wp.vec3, device="cpu")
    body_q = wp.array(bt.astype(np.float32), dtype=wp.transform, device="cpu")
    out_h, out_f = shape_height_warp(table, body_q, height=height, foot_points=feet)
    assert out_h is height and out_f is feet
    np.testing.assert_allclose(height.numpy(), shape_height_numpy(shapes, bt)[0], atol=2e-5)


def test_shape_height_validates_inputs(rng):
    shapes = random_shapes(rng)
    with pytest.raises(ValueError, match="shape"):
        shape_height(shapes, np.zeros((4, BODIES, 6)))
    with pytest.raises(ValueError, match="bodies"):
        shape_height(shapes, random_transforms(rng, 4)[:, :2])
    bad = random_transforms(rng, 4)
    bad[1, 2, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        shape_height(shapes, bad)
    with pytest.raises(ValueError, match="real numbers"):
        shape_height(shapes, np.full((4, BODIES, 7), "x"))
    wrong_foot = BodyShapes(shapes.body, shapes.kind, shapes.pos, shapes.quat, shapes.size,
                            np.array([0, 1, 2, 99], np.int32), shapes.names)
    with pytest.raises(ValueError, match="foot"):
        shape_height(wrong_foot, random_transforms(rng, 4))
    with pytest.raises(ValueError, match="wp.array"):
        shape_height_warp(warp_shapes(shapes, "cpu"), random_transforms(rng, 4))


# --- skate kernel ----------------------------------------------------------------------------


def test_skate_hand_computed():
    # 2 points, 3 frames; point 0 is in contact throughout and slides 3-4-5 then stays,
    # point 1 touches only in frame 1 (never in two consecutive frames)
    p = np.array(
        [
            [[0.0, 0.0, 0.0], [0.0, 0.0, 0.10]],
            [[0.03, 0.04, 0.004], [1.0, 0.0, 0.0]],
            [[0.03, 0.04, -0.01], [2.0, 0.0, 0.02]],
        ]
    )
    np.testing.assert_allclose(skate_per_transition_numpy(p), [0.05, 0.0])
    np.testing.assert_allclose(skate_per_transition(p), [0.05, 0.0], atol=1e-7)


def test_skate_matches_numpy_on_random_points(rng):
    p = rng.normal(scale=0.05, size=(200, 4, 3))
    p[..., 2] = rng.uniform(-0.01, 0.02, size=(200, 4))
    ref = skate_per_transition_numpy(p, 0.005)
    assert 0 < np.count_nonzero(ref) < ref.size
    np.testing.assert_allclose(skate_per_transition(p, 0.005), ref, atol=1e-6)
    np.testing.assert_allclose(skate_warp(wp.array(p.astype(np.float32), dtype=wp.vec3)).numpy(), ref, atol=1e-6)


def test_skate_short_clips_and_validation():
    assert skate_per_transition(np.zeros((1, 4, 3))).shape == (0,)
    assert skate_per_transition(np.zeros((0, 4, 3))).shape == (0,)
    with pytest.raises(ValueError, match="shape"):
        skate_per_transition(np.zeros((5, 4, 2)))
    with pytest.raises(ValueError, match="entries"):
        skate_warp(wp.zeros((5, 4), dtype=wp.vec3), skate=wp.zeros(5, dtype=wp.float32))


# --- mpjpe kernel ----------------------------------------------------------------------------


def test_mpjpe_matches_numpy_on_random_joints(rng):
    a = rng.normal(size=(50, 22, 3))
    b = a + rng.normal(scale=0.05, size=a.shape)
    ref = mpjpe_per_frame_numpy(a, b)
    np.testing.assert_allclose(mpjpe_per_frame(a, b), ref, atol=1e-6)
    wa = wp.array(a.astype(np.float32), dtype=wp.vec3)
    wb = wp.array(b.astype(np.float32), dtype=wp.vec3)
    np.testing.assert_allclose(mpjpe_warp(wa, wb).numpy(), ref, atol=1e-6)


def test_mpjpe_hand_computed():
    a = np.zeros((1, 2, 3))
    b = np.array([[[0.3, 0.4, 0.0], [0.0, 0.0, 0.1]]])
    np.testing.assert_allclose(mpjpe_per_frame(a, b), [0.3], atol=1e-7)


def test_mpjpe_validation():
    with pytest.raises(ValueError, match="same shape"):
        mpjpe_per_frame(np.zeros((3, 22, 3)), np.zeros((3, 24, 3)))
    with pytest.raises(ValueError, match="shape"):
        mpjpe_per_frame(np.zeros((3, 22)), np.zeros((3, 22)))
    with pytest.raises(ValueError, match="vec3"):
        mpjpe_warp(wp.zeros((3, 22), dtype=wp.float32), wp.zeros((3, 22), dtype=wp.float32))


# --- runtime ---------------------------------------------------------------------------------


def test_warp_device_names():
    assert warp_device("cpu").is_cpu
    assert warp_device(warp_device("cpu")) is warp_device("cpu")
    with pytest.raises(ValueError, match="unknown Warp device"):
        warp_device("tpu:3")
