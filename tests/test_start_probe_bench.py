"""benchmarks/start_probe.py: the first frame's velocities scaled, nothing else, and refine's own preparation back after."""

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import start_probe  # noqa: E402

from _tiny import SAMPLE  # noqa: E402


def test_only_frame_zero_velocities_are_scaled_and_the_input_is_kept():
    rng = np.random.default_rng(0)
    arrays = {k: rng.normal(size=(5, 3)) for k in (*start_probe.VELOCITY_ARRAYS, "body_pos", "joint_q")}
    given = {k: v.copy() for k, v in arrays.items()}
    out = start_probe.scaled_first_velocities(arrays, 0.25)
    for k in arrays:
        assert np.array_equal(arrays[k], given[k])  # the input is not changed
        assert np.array_equal(out[k][1:], given[k][1:])
    for k in start_probe.VELOCITY_ARRAYS:
        assert np.allclose(out[k][0], 0.25 * given[k][0])
    assert np.array_equal(out["body_pos"], given["body_pos"]) and np.array_equal(out["joint_q"], given["joint_q"])


def test_a_variant_refines_and_puts_refines_preparation_back():
    from morph_warp.assets import asset_path
    from morph_warp.pipeline import refine
    from morph_warp.pipeline.policy import load_policy

    policy = load_policy(asset_path("default_policy.pt"))
    clip = refine.read_inputs([SAMPLE])[0]
    before = refine.prepare_reference
    result = start_probe._refine_variant([clip], policy, 0.25, 0.0)
    assert refine.prepare_reference is before
    assert len(result.clips) == 1 and result.simulated[0].body_q.shape[0] > 1
    assert policy.env_config.float_window_s != 0.25  # the policy itself is not changed
