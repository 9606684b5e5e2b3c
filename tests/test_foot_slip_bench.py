"""The standing-foot slip of ``benchmarks/foot_slip.py`` on box motions whose answer is known."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import foot_slip as S  # noqa: E402

from morph_warp.motion import quat  # noqa: E402
from morph_warp.motion.body_shapes import smpl_body_shapes  # noqa: E402

FLOOR = 0.0025


def _one_foot(positions, yaw=None):
    """(T, 24, 7) body frames with every body at the identity orientation (or turned by ``yaw`` about Z) and the
    left-ankle body at ``positions``; the other bodies sit 1 m up, off the floor."""
    shapes = smpl_body_shapes()
    foot = int(shapes.foot[0])
    body = int(shapes.body[foot])
    t = len(positions)
    bt = np.zeros((t, 24, 7))
    bt[..., 2] = 1.0
    bt[..., 6] = 1.0
    # put the box's centre at positions, its bottom face sunk 1 mm below the floor
    q = np.tile([0.0, 0.0, 0.0, 1.0], (t, 1)) if yaw is None else quat.from_axis_angle(np.outer(yaw, [0.0, 0.0, 1.0]))
    offset = quat.rotate(q, np.asarray(shapes.pos[foot]))
    bt[:, body, :3] = np.asarray(positions) - offset
    bt[:, body, 3:] = q
    return shapes, bt, foot


def _flat(xs, half_height):
    return np.stack([xs, np.zeros_like(xs), np.full_like(xs, FLOOR + half_height - 0.001)], -1)


def test_box_corners_of_an_untilted_box_span_its_size():
    shapes, bt, foot = _one_foot(_flat(np.zeros(2), 0.03))
    c = S.box_corners(shapes, bt, [foot])
    assert c.shape == (2, 1, 8, 3)
    np.testing.assert_allclose(c[0, 0].max(0) - c[0, 0].min(0), 2 * np.asarray(shapes.size[foot]), atol=1e-12)


def test_a_flat_foot_pushed_along_slips_by_its_step_and_one_held_still_does_not():
    shapes = smpl_body_shapes()
    hz = float(shapes.size[shapes.foot[0], 2])
    sliding = _one_foot(_flat(np.arange(10) * 0.003, hz))
    slip, twist = S.standing_slip(S.box_corners(sliding[0], sliding[1], [sliding[2]]), FLOOR)
    assert slip.size == 9
    np.testing.assert_allclose(slip, 0.003, atol=1e-12)
    np.testing.assert_allclose(twist, 0.0, atol=1e-9)
    still = _one_foot(_flat(np.zeros(10), hz))
    slip, _ = S.standing_slip(S.box_corners(still[0], still[1], [still[2]]), FLOOR)
    assert slip.size == 9 and np.all(slip < 1e-12)


def test_a_foot_above_the_floor_does_not_stand_and_a_turning_one_twists():
    shapes = smpl_body_shapes()
    hz = float(shapes.size[shapes.foot[0], 2])
    lifted = _one_foot(_flat(np.arange(5) * 0.01, hz + 0.002))
    slip, _ = S.standing_slip(S.box_corners(lifted[0], lifted[1], [lifted[2]]), FLOOR)
    assert slip.size == 0
    assert S.summary(slip, slip)["slip_median_mm"] is None
    turning = _one_foot(_flat(np.zeros(6), hz), yaw=np.arange(6) * np.deg2rad(2.0))
    slip, twist = S.standing_slip(S.box_corners(turning[0], turning[1], [turning[2]]), FLOOR)
    assert slip.size == 5
    np.testing.assert_allclose(np.degrees(twist), 2.0, atol=1e-9)
    np.testing.assert_allclose(slip, 0.0, atol=1e-12)
    assert S.summary(slip, twist)["twist_median_deg"] == pytest.approx(2.0)


def test_touching_counts_a_box_on_one_corner_but_standing_does_not():
    shapes = smpl_body_shapes()
    foot = int(shapes.foot[0])
    corners = S.box_corners(*_one_foot(_flat(np.zeros(4), float(shapes.size[foot, 2]) + 0.002))[:2], [foot])
    corners[:, 0, 0, 2] = FLOOR - 0.001  # one corner dips into the floor
    assert S.touching_count(corners, FLOOR) == 3
    assert S.standing_slip(corners, FLOOR)[0].size == 0


def test_the_control_box_holds_under_half_its_weight_and_slides_over_its_weight():
    from morph_warp.sim.env import EnvConfig

    held, slid = S.box_push_drift((0.5, 1.5), EnvConfig())
    assert held["drift_mm_s"] < 20.0  # static friction, mu = 1, up to the soft contact's creep
    assert slid["drift_mm_s"] > 1000.0
