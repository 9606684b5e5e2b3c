"""``benchmarks/skate_breakdown.py``: Skate split into a foot's material slip and its contact point rolling."""

import sys
from pathlib import Path

import numpy as np
import pytest

from morph_warp.motion import quat
from morph_warp.motion.body_shapes import BOX, SPHERE, BodyShapes

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import skate_breakdown as S  # noqa: E402


def one_shape(kind: int, size) -> BodyShapes:
    return BodyShapes(body=np.zeros(1, np.int32), kind=np.array([kind], np.int32), pos=np.zeros((1, 3)),
                      quat=np.array([[0.0, 0.0, 0.0, 1.0]]), size=np.array([size], float),
                      foot=np.zeros(4, np.int32), names=("s",))


def test_a_flat_foot_sliding_is_all_slip():
    frames, step = 10, 0.004  # 4 mm a frame along x, the box's sole on the floor
    bt = np.zeros((frames, 1, 7))
    bt[:, 0, 0] = step * np.arange(frames)
    bt[:, 0, 2] = 0.02
    bt[:, 0, 6] = 1.0
    parts = S.skate_parts(one_shape(BOX, (0.1, 0.05, 0.02)), bt)
    np.testing.assert_allclose(parts["skate"], step, atol=1e-12)
    np.testing.assert_allclose(parts["slip"], step, atol=1e-12)
    np.testing.assert_allclose(parts["roll"], 0.0, atol=1e-12)
    assert (parts["contact"] == 4).all()


@pytest.mark.parametrize("yaw", [0.0, np.pi / 2])
def test_a_rolling_ball_is_almost_all_roll(yaw):
    """The ball rolls along +x without slipping: centre at r * theta, turning about the world's +y. Its body frame is
    also turned by a fixed ``yaw`` about its own z, so consecutive rotations do not commute (composing them in the
    wrong order would move the carried point)."""
    r, dtheta, frames = 0.05, 0.02, 30
    theta = dtheta * np.arange(frames)
    bt = np.zeros((frames, 1, 7))
    bt[:, 0, 0] = r * theta
    bt[:, 0, 2] = r
    roll = quat.from_axis_angle(np.stack([np.zeros(frames), theta, np.zeros(frames)], axis=-1))
    bt[:, 0, 3:] = quat.multiply(roll, quat.from_axis_angle(np.array([0.0, 0.0, yaw])))
    parts = S.skate_parts(one_shape(SPHERE, (r, 0.0, 0.0)), bt)
    np.testing.assert_allclose(parts["skate"], r * dtheta, rtol=1e-9)
    np.testing.assert_allclose(parts["roll"], r * np.sin(dtheta), rtol=1e-9)
    # the material point lifts off along a cycloid: horizontally r (dtheta - sin dtheta), about 7e-8 m here
    np.testing.assert_allclose(parts["slip"], r * (dtheta - np.sin(dtheta)), rtol=1e-6)
    assert parts["slip"].max() < 1e-3 * parts["skate"].min()


def test_a_foot_off_the_floor_counts_nothing():
    bt = np.zeros((5, 1, 7))
    bt[:, 0, 0] = np.arange(5) * 0.01
    bt[:, 0, 2] = 0.1
    bt[:, 0, 6] = 1.0
    parts = S.skate_parts(one_shape(BOX, (0.1, 0.05, 0.02)), bt)
    assert not parts["skate"].any() and not parts["slip"].any() and not parts["contact"].any()


def test_the_breakdown_reads_a_refine_output_and_its_skate_is_the_reports(tmp_path):
    from morph_warp.metrics import motion_metrics
    from morph_warp.motion.formats import refined
    from morph_warp.motion.motion import Motion
    from morph_warp.motion.procedural.compose import generate_clip

    walk = generate_clip(seed=3, index=0, categories=("walk",), seconds=4.0)
    assert walk.rotations is not None
    drift = 0.003 * np.arange(walk.frame_count)  # the whole body slides 3 mm a frame sideways, planted feet too
    walk.root_translation[:, 1] += drift
    walk.joints[..., 1] += drift[:, None]
    metrics = motion_metrics(walk)
    given = motion_metrics(Motion(joints=walk.joints, fps=walk.fps))  # what refine measures of an input of joints
    body_q = np.zeros((walk.frame_count, 24, 7), np.float32)
    clips = [refined.RefinedClip(
        name=name, condition="walk", fps=walk.fps, input_joints=walk.joints, refined_joints=walk.joints,
        refined_body_q=body_q, refined_rotations=walk.rotations, refined_root_translation=walk.root_translation,
        mpjpe_mm=0.0, accepted=accepted, failed=False, simulated_frames=walk.frame_count, metrics_before=given,
        metrics_after=metrics, metrics_refined=metrics) for name, accepted in (("kept", True), ("rejected", False))]
    path = refined.write(tmp_path / "out.npz", clips)
    out = S.set_breakdown(path)
    assert out["accepted"] == 1 and out["clips_total"] == 2 and list(out["clips"]) == ["kept"]
    row = out["clips"]["kept"]
    # the file holds float32 arrays; the report's Skate was measured on the float64 motion
    assert row["skate_mm"] == pytest.approx(row["report_skate_mm"], rel=1e-3)
    assert row["slip_mm"] + row["roll_mm"] >= row["skate_mm"] - 1e-9
    # a generated walk plants its feet, so what the drift adds is slip, not roll
    assert row["slip_mm"] == pytest.approx(3.0, abs=0.01)
    assert row["roll_mm"] < 0.05
    assert 0.0 < row["contact_share"] <= 1.0
    # the input (joints only, posed by inverse kinematics) against the report's "before" Skate of the same joints
    assert row["input_skate_mm"] == pytest.approx(row["input_report_skate_mm"], rel=1e-3)
    # posed by inverse kinematics the feet also turn a little, which moves the lowest points (roll), not the slip
    assert row["input_slip_mm"] == pytest.approx(3.0, abs=0.15)


def test_a_set_argument_needs_a_name_and_a_path():
    import argparse

    import _report

    assert S._report.named_path("walks=out.npz") == ("walks", Path("out.npz"))
    for bad in ("out.npz", "=out.npz", "walks="):
        with pytest.raises(argparse.ArgumentTypeError):
            _report.named_path(bad)
