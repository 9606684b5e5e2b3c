"""benchmarks/refine_repeat.py: two CPU refines of a clip are bit-equal, and the comparison sees a changed one."""

import dataclasses
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import refine_repeat  # noqa: E402

from _tiny import SAMPLE  # noqa: E402


def test_cpu_refines_repeat_bit_for_bit_and_a_changed_run_is_seen():
    from morph_warp.assets import asset_path
    from morph_warp.pipeline.policy import load_policy
    from morph_warp.pipeline.refine import read_inputs, refine_motions

    policy = load_policy(asset_path("default_policy.pt"))
    clip = read_inputs([SAMPLE])[0]
    first, second = (refine_motions([clip], policy, device="cpu", workers=1) for _ in range(2))
    same = refine_repeat.compare_runs(first, second)
    assert same == {"bit_equal_clips": 1, "max_mpjpe_diff_mm": 0.0, "verdict_changed": []}

    moved = first.simulated[0].body_q.copy()
    moved[-1, 0, 0] += 1e-6
    changed = dataclasses.replace(first, simulated=[dataclasses.replace(first.simulated[0], body_q=moved)],
                                  clips=[dataclasses.replace(first.clips[0], mpjpe_mm=first.clips[0].mpjpe_mm + 2.5,
                                                             accepted=not first.clips[0].accepted)])
    diff = refine_repeat.compare_runs(first, changed)
    assert diff["bit_equal_clips"] == 0
    assert abs(diff["max_mpjpe_diff_mm"] - 2.5) < 1e-9
    assert diff["verdict_changed"] == [clip.name]
