"""benchmarks/mass_factor.py on CPU: the sparse arm runs first and is the drift baseline, each arm's factorisation
reaches the solver that refines the clips, and the two factorisations give near the same refined motion."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import _mass_factor_choice  # noqa: E402
import mass_factor  # noqa: E402


def test_both_factorisations_refine_the_clips_and_the_sparse_one_is_the_baseline(tiny_checkpoint, monkeypatch):
    from morph_warp.assets import asset_path
    from morph_warp.pipeline.policy import load_policy

    policy = load_policy(tiny_checkpoint)
    assert mass_factor.with_mass_factor(policy, False).env_config.dense_mass_factor is False
    assert mass_factor.with_mass_factor(policy, True).env_config.dense_mass_factor is True
    written = {}
    monkeypatch.setattr(mass_factor._report, "write_result", lambda name, payload: written.update({name: payload}) or name)
    code = mass_factor.main(["--checkpoint", str(tiny_checkpoint), "--motions", str(asset_path("samples/run_in_circle_results.npy")),
                             "--steps", "6", "--batch", "2", "--name", "t"])
    sparse, dense = written["t"]["arms"]
    assert code == 0 and sparse["dense_mass_factor"] is False and dense["dense_mass_factor"] is True
    assert all(c["drift_mm"] == 0.0 for c in sparse["per_clip"].values())
    assert set(sparse["per_clip"]) == set(dense["per_clip"]) and dense["load"]["steps"] == 6
    # float rounding apart, the same physics: the refined body origins stay within a few cm on this short clip
    assert all(c["drift_mm"] < 50.0 for c in dense["per_clip"].values())


def test_the_mass_factor_flag_keeps_or_sets_the_checkpoint_s_factorisation(tiny_checkpoint):
    import argparse

    import pytest

    from morph_warp.pipeline.policy import load_policy

    policy = load_policy(tiny_checkpoint)
    parser = argparse.ArgumentParser()
    _mass_factor_choice.add_mass_factor_flag(parser)
    assert parser.parse_args([]).mass_factor == "checkpoint"
    assert _mass_factor_choice.chosen_mass_factor(policy, "checkpoint") is policy
    for choice, dense in (("sparse", False), ("dense", True)):
        chosen = _mass_factor_choice.chosen_mass_factor(policy, choice)
        assert chosen.env_config.dense_mass_factor is dense and chosen.actor_critic is policy.actor_critic
    with pytest.raises(ValueError, match="mass factor"):
        _mass_factor_choice.chosen_mass_factor(policy, "banded")
