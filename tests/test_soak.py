"""The soak benchmark's code path (``benchmarks/soak.py``), small on the CPU: extreme references, random
large actions, injected NaN states; no crash, every fault caught and reset, other worlds untouched."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import soak  # noqa: E402


@pytest.fixture(scope="module")
def reference():
    return soak.build_soak_reference(seconds=4.0)


def test_extreme_references_are_extreme(reference):
    names = list(reference.names)
    assert names[0] == "clean_walk" and len(names) == 8
    speed = np.linalg.norm(reference.body_vel[:, 0], axis=-1)
    start, length = reference.clip_start, reference.clip_length
    per_clip = {n: speed[s:s + l].max() for n, s, l in zip(names, start, length)}
    assert per_clip["clean_walk"] < 5.0 and per_clip["root_300mps"] > 250.0 and per_clip["teleport_25m"] > 300.0
    heights = {n: reference.body_pos[s:s + l, 0, 2].mean() for n, s, l in zip(names, start, length)}
    assert heights["flying_15m"] > 15.0 and heights["buried_1p5m"] < -0.5
    assert np.isfinite(reference.joint_qd).all() and np.abs(reference.joint_qd).max() > 30.0


def test_small_soak_has_no_crash_and_catches_every_fault(reference):
    from morph_warp.sim.env import EnvConfig, ImitationEnv

    env = ImitationEnv(reference, EnvConfig(world_count=4, seed=1), device="cpu")
    out = soak.run_soak(env, steps=60, action_scale=3.0, fault_every=15, seed=1)
    assert out["crashes"] == 0, out["crash_messages"]
    assert out["world_steps"] == 240 and out["steps"] == 60
    assert out["injected_faults"] == 4 and out["injected_faults_caught"] == 4
    assert out["nonfinite_resets"] >= 4
    # every non-finite world was reset inside its step: nothing non-finite is ever observed
    assert out["nonfinite_state_after_step"] == 0 and out["nonfinite_obs_or_reward_after_step"] == 0
    assert 0 < out["terminations"] <= 240 and out["world_steps_per_s"] > 0
    assert sum(out["terminations_by_clip"].values()) == out["terminations"]
    assert sum(out["nonfinite_resets_by_clip"].values()) == out["nonfinite_resets"]
    assert np.isfinite(env.obs.numpy()).all()


def test_a_world_going_nan_leaves_the_others_untouched(reference):
    iso = soak.isolation_check(reference, device="cpu", worlds=4, steps=30, fault_at=10, fault_world=2, seed=0)
    assert iso["fault_detected"] and iso["fault_world_finite_after"]
    assert not iso["nonfinite_in_other_worlds"]
    # on the CPU the runs are bitwise reproducible, so the other worlds match exactly
    assert iso["max_diff_repeat"] == 0.0 and iso["max_diff_other_worlds"] == 0.0
    assert iso["isolated"]


def test_soak_main_writes_its_record(tmp_path, capsys):
    code = soak.main(["--device", "cpu", "--worlds", "2", "--world-steps", "40", "--fault-every", "5",
                      "--isolation-worlds", "2", "--isolation-steps", "8", "--results", str(tmp_path)])
    text = capsys.readouterr().out
    assert code == 0, text
    assert "verdict: PASS" in text and "injected_faults_caught" in text
    record = json.loads((tmp_path / "soak_cpu.json").read_text())
    assert record["benchmark"] == "soak" and record["pass"] is True and record["card"] == "cpu"
    assert record["soak"]["world_steps"] == 40 and record["soak"]["injected_faults_caught"] == 4
