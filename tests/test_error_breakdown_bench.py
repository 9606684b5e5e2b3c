"""The error split of ``benchmarks/error_breakdown.py`` on made-up poses whose answer is known."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import error_breakdown as E  # noqa: E402

LEFT, RIGHT = 1, 2


def _poses(frames=40, seed=0):
    """(F, 24, 3) bodies: a pelvis walking along +x, the others at random fixed offsets from it (hips at +-y)."""
    rng = np.random.default_rng(seed)
    offsets = rng.normal(scale=0.3, size=(24, 3))
    offsets[0] = 0.0
    offsets[LEFT], offsets[RIGHT] = [0.0, 0.1, -0.05], [0.0, -0.1, -0.05]
    pelvis = np.stack([np.linspace(0.0, 2.0, frames), np.zeros(frames), np.full(frames, 0.9)], -1)
    return pelvis[:, None] + offsets[None]


def test_a_shifted_body_is_all_pelvis_error():
    ref = _poses()
    sim = ref + np.array([0.03, 0.04, 0.0])  # 50 mm off, the same posture
    b = E.breakdown(sim, ref, LEFT, RIGHT)
    assert b["global"] == pytest.approx(50.0) and b["pelvis_xy"] == pytest.approx(50.0)
    assert b["pelvis_z"] == pytest.approx(0.0, abs=1e-9)
    assert b["root_relative"] == pytest.approx(0.0, abs=1e-9) and b["posture"] == pytest.approx(0.0, abs=1e-9)
    assert b["first_quarter"] == pytest.approx(50.0) and b["last_quarter"] == pytest.approx(50.0)


def test_a_turned_body_is_root_relative_error_but_no_posture_error():
    ref = _poses()
    rel = ref - ref[:, :1]
    turn = np.full(len(ref), np.deg2rad(30.0))
    sim = ref[:, :1] + E.rotate_z(rel, turn)
    b = E.breakdown(sim, ref, LEFT, RIGHT)
    assert b["pelvis_xy"] == pytest.approx(0.0, abs=1e-9)
    assert b["root_relative"] > 50.0
    assert b["posture"] == pytest.approx(0.0, abs=1e-6)


def test_drift_shows_in_the_last_quarter_and_per_body():
    ref = _poses()
    sim = ref.copy()
    sim[:, :, 0] += np.linspace(0.0, 0.2, len(ref))[:, None]  # drifts ahead by up to 200 mm
    sim[:, 5] += [0.0, 0.0, 0.1]  # one body 100 mm high throughout
    b = E.breakdown(sim, ref, LEFT, RIGHT)
    assert b["last_quarter"] > 3 * b["first_quarter"]
    assert int(np.argmax(b["per_body"])) == 5


def test_a_trailing_body_is_late_and_behind():
    """A simulation that is the reference two frames late trails it along the walk by two frames' travel."""
    ref = _poses(frames=60)
    sim = ref.copy()
    sim[2:] = ref[:-2]
    b = E.breakdown(sim, ref, LEFT, RIGHT)
    assert b["lag_frames"] == 2
    per_frame = 2.0 / 59  # metres the pelvis travels per frame
    assert b["pelvis_along"] == pytest.approx(-1000 * 2 * per_frame * 58 / 60, rel=1e-6)
    assert E.best_lag_frames(ref, ref) == 0


def test_the_time_profile_finds_the_window_where_the_error_is_and_the_reference_speed():
    ref = _poses(frames=40)  # the pelvis walks 2 m in 39 steps
    sim = ref.copy()
    sim[20:30] += np.array([0.0, 0.0, 0.08])  # 80 mm high in frames 20-29 only
    tp = E.time_profile(sim, ref, frames_per_bin=10)
    assert tp["worst_bin"] == 2
    assert tp["mpjpe_mm"] == pytest.approx([0.0, 0.0, 80.0, 0.0], abs=1e-9)
    step = 2.0 / 39
    assert tp["ref_step_m"][1] == pytest.approx(step) and tp["ref_step_m"][0] == pytest.approx(step * 9 / 10)


def test_the_time_profile_keeps_a_short_last_window():
    ref = _poses(frames=25)
    tp = E.time_profile(ref + 0.01, ref, frames_per_bin=10)
    assert len(tp["mpjpe_mm"]) == 3 and tp["mpjpe_mm"][2] == pytest.approx(1000 * np.sqrt(3) * 0.01)


def test_the_time_profile_speed_is_the_reference_pelvis_horizontal_step_alone():
    """The reference pelvis also bobs up and down, another body moves on its own and the simulation drifts sideways:
    none of it is in the speed, which is the reference pelvis's horizontal step."""
    frames = 40
    ref = _poses(frames=frames)
    t = np.arange(frames)
    ref[:, 0, 2] += 0.05 * np.sin(t)  # vertical pelvis motion: not horizontal speed
    ref[:, 5, :2] += np.stack([0.1 * t, -0.07 * t], -1)  # body 5 walks off on its own
    sim = ref.copy()
    sim[:, :, 1] += 0.01 * t[:, None]  # the simulation drifts along y, more every frame
    tp = E.time_profile(sim, ref, frames_per_bin=10)
    step = 2.0 / 39
    assert tp["ref_step_m"][1:] == pytest.approx([step] * 3)
    expected = 1000 * np.array([np.mean(0.01 * t[i:i + 10]) for i in range(0, frames, 10)])
    assert tp["mpjpe_mm"] == pytest.approx(expected.tolist())
    assert tp["worst_bin"] == 3


def test_the_time_profile_of_no_frames_has_no_worst_window():
    empty = np.zeros((0, 24, 3))
    assert E.time_profile(empty, empty, frames_per_bin=5) == {"mpjpe_mm": [], "ref_step_m": [], "worst_bin": None}
