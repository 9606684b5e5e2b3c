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
