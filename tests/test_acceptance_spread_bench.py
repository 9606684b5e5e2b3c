"""benchmarks/acceptance_spread.py: a clip moved rigidly along the floor is the same task for the simulation."""

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import acceptance_spread  # noqa: E402

from _tiny import SAMPLE  # noqa: E402


def _sample():
    from morph_warp.pipeline.refine import read_inputs

    return read_inputs([SAMPLE])[0]


def test_a_rigid_move_keeps_the_shape_and_heights_and_moves_the_start():
    clip = _sample()
    moved = acceptance_spread.moved_rigidly(clip, 2.0, (0.7, -0.4))
    pair = lambda j: np.linalg.norm(j[:, :, None] - j[:, None, :], axis=-1)  # noqa: E731
    assert np.allclose(pair(moved.joints), pair(clip.joints), atol=1e-9)
    assert np.allclose(moved.joints[..., 2], clip.joints[..., 2], atol=1e-9)
    start = clip.root_translation[0] if clip.root_translation is not None else clip.joints[0, 0]
    moved_start = moved.root_translation[0] if moved.root_translation is not None else moved.joints[0, 0]
    assert np.allclose(moved_start[:2] - start[:2], [0.7, -0.4], atol=1e-9)
    assert not np.allclose(moved.joints[-1, 0, :2] - moved_start[:2], clip.joints[-1, 0, :2] - start[:2])  # turned
    sets = acceptance_spread.moved_sets([clip], 2, 1.0, seed=3)
    again = acceptance_spread.moved_sets([clip], 2, 1.0, seed=3)
    assert len(sets) == 3 and sets[0][0] is clip
    assert np.array_equal(sets[2][0].joints, again[2][0].joints) and not np.array_equal(sets[1][0].joints, sets[2][0].joints)
    assert acceptance_spread.spread([[True, False], [True, True]]) == {
        "accepted_per_repeat": [1, 2], "mean": 1.5, "min": 1, "max": 2}


def test_the_moved_clip_refines_like_the_clip():
    from morph_warp.assets import asset_path
    from morph_warp.pipeline.policy import load_policy
    from morph_warp.pipeline.refine import refine_motions

    policy = load_policy(asset_path("default_policy.pt"))
    clip = _sample()
    given, moved = (refine_motions([m], policy, device="cpu", workers=1).clips[0]
                    for m in (clip, acceptance_spread.moved_rigidly(clip, 2.0, (0.7, -0.4))))
    assert given.accepted == moved.accepted and given.failed == moved.failed
    # rounding, not a different task: 81.4 against 83.5 mm with the bundled policy of 2026-12-23 (rounding alone moves
    # this clip's MPJPE by up to 12 mm between placements); a policy that saw the absolute position or heading would
    # be off its training distribution here
    assert abs(given.mpjpe_mm - moved.mpjpe_mm) < 30.0
