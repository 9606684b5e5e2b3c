"""The survival benchmark's zero-action controller (``benchmarks/survival.py``): the same policy code with a mean
action of 0, the policy it copies left as it was."""

import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import survival  # noqa: E402


def test_zero_action_policy_acts_zero_and_leaves_the_policy_alone():
    from morph_warp.assets import asset_path
    from morph_warp.pipeline.policy import load_policy

    policy = load_policy(asset_path("default_policy.pt"))
    obs = torch.randn(5, policy.observation_size, generator=torch.Generator().manual_seed(0))
    before = policy.act(obs).clone()
    zero = survival.zero_action_policy(policy)
    assert torch.equal(zero.act(obs), torch.zeros_like(before))
    assert before.abs().max() > 0 and torch.equal(policy.act(obs), before)
    assert zero.env_config == policy.env_config and zero.observation_size == policy.observation_size
