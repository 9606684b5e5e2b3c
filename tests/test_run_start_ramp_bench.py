"""``benchmarks/run_start_ramp.py``: the held-out runs' indices and the peak acceleration of the centre of mass."""

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import run_start_ramp as R  # noqa: E402


def test_peak_acceleration_of_a_body_speeding_up_at_a_constant_rate():
    fps, a = 30.0, 2.5
    t = np.arange(60) / fps
    joints = np.zeros((60, 22, 3))
    joints[..., 0] = (0.5 * a * t**2)[:, None]  # every joint moves together along x
    joints[..., 2] = np.linspace(0.0, 1.6, 22)  # a standing height profile, constant
    assert abs(R.peak_com_acceleration(joints, fps) - a) < 1e-6


def test_run_indices_are_the_clips_whose_category_is_run():
    from morph_warp.motion.procedural import generate_clip

    indices = R.run_indices(seed=2, count=2, set_size=40)
    assert len(indices) == 2
    for i in indices:
        assert generate_clip(seed=2, index=i).source["category"] == "run"
    first_other = next(i for i in range(40) if i not in R.run_indices(2, 40, 40))
    assert generate_clip(seed=2, index=first_other).source["category"] != "run"


def test_trailing_measures_the_pelvis_behind_along_the_travel():
    t = np.arange(40, dtype=np.float64)
    reference = np.zeros((40, 2, 3))
    reference[:, :, 0] = 0.1 * t[:, None]  # travels +x at 0.1 m a frame
    reference[:, :, 2] = 0.9
    body_q = np.zeros((30, 2, 7))
    body_q[:, :, 0] = 0.05 * t[:30, None]  # half as fast, so 1.45 m behind at frame 29
    body_q[:, :, 2] = 0.3  # and down
    out = R.trailing(body_q, reference, skip=10)
    assert abs(out["trail_m"] - (2.9 - 1.45)) < 1e-9
    assert out["pelvis_height_m"] == 0.3 and out["reference_pelvis_height_m"] == 0.9
    assert abs(out["path_ratio"] - 0.5) < 1e-9
    assert R.trailing(body_q[:11], reference, skip=10)["path_ratio"] is None
