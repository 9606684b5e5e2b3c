"""The training-breakdown benchmark's timers (``benchmarks/train_breakdown.py``): they pass every attribute and
return value through, add the wall time of each call and sample the solver load once per env step."""

import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import train_breakdown  # noqa: E402


class _Env:
    world_count = 3
    obs = torch.zeros(3, 2)

    def step(self, actions=None):
        time.sleep(0.02)
        self.obs = self.obs + 1.0
        return self.obs, torch.ones(3), torch.zeros(3, dtype=torch.int32)


class _Load:
    samples = 0

    def sample(self):
        self.samples += 1


def test_timed_env_forwards_and_times_every_step():
    env, load, syncs = _Env(), _Load(), []
    timed = train_breakdown.TimedEnv(env, lambda: syncs.append(1), load)
    assert timed.world_count == 3
    for _ in range(2):
        obs, reward, done = timed.step(torch.zeros(3, 4))
    assert torch.equal(obs, torch.full((3, 2), 2.0)) and torch.equal(timed.obs, env.obs)
    assert 0.04 <= timed.seconds < 1.0
    assert load.samples == 2 and len(syncs) == 4  # before and after each step


def test_timed_reward_returns_the_function_value_and_its_time():
    def slow(before, after, done):
        time.sleep(0.01)
        return (after - before).sum(-1)

    timed = train_breakdown.TimedReward(slow, lambda: None)
    out = timed(torch.zeros(2, 3), torch.ones(2, 3), torch.zeros(2))
    assert torch.equal(out, torch.full((2,), 3.0)) and 0.01 <= timed.seconds < 1.0


class _Policy:
    config = {"ppo": {"bf16": True, "steps_per_env": 16}}


def test_ppo_config_sets_the_precision_whatever_the_checkpoint_has():
    # the twenty-eighth session's bf16 checkpoint timed "bf16 against float32" as bf16 against bf16
    assert train_breakdown.ppo_config(_Policy()).bf16 is True
    assert train_breakdown.ppo_config(_Policy(), bf16=False).bf16 is False
    assert train_breakdown.ppo_config(_Policy(), bf16=True).bf16 is True
    assert train_breakdown.ppo_config(_Policy(), bf16=False).steps_per_env == 16
