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
