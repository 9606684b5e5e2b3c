"""The PPO layer on CPU: GAE by hand, the normaliser against numpy, PPO and the runner on a toy reaching task."""

import ast
import dataclasses
import inspect
import io
import math

import numpy as np
import pytest
import torch

from morph_warp.rl import (PPO, ActorCritic, OnPolicyRunner, PPOConfig, RolloutStorage, RunningNormalizer, VecEnv,
                           compute_gae)
from morph_warp.rl import config as config_module


class ReachEnv:
    """A 1-D target-reaching task with the vector-env surface of ``ImitationEnv``.

    Each world has a position x and a target g in [-1, 1]; the action moves x by 0.2 * clip(a, -1, 1).
    Terms: reach = exp(-2 |g - x|) and effort = -a^2; reward = reach + 0.1 * effort. Episodes end by
    termination when |g - x| > 3 and by truncation after ``horizon`` steps; done worlds are reset
    inside ``step`` and ``obs`` (written in place, like the real env's view) is then the new first observation.
    """

    term_names = ("reach", "effort")

    def __init__(self, world_count=32, horizon=12, seed=0, record=False):
        self.world_count, self.horizon = world_count, horizon
        self.observation_size, self.action_size = 2, 1
        self.gen = torch.Generator().manual_seed(seed)
        n = world_count
        self.x, self.g = torch.zeros(n), torch.zeros(n)
        self.obs = torch.zeros(n, 2)
        self.actions = torch.zeros(n, 1)
        self.reward, self.terms, self.mpjpe = torch.zeros(n), torch.zeros(n, 2), torch.zeros(n)
        self.terminated, self.truncated, self.done = (torch.zeros(n, dtype=torch.int32) for _ in range(3))
        self.episode_return, self.episode_length = torch.zeros(n), torch.zeros(n, dtype=torch.int32)
        self.record = record
        self.history = []

    def _reset(self, mask):
        self.x[mask] = 0.0
        self.g[mask] = torch.rand(int(mask.sum()), generator=self.gen) * 2 - 1

    def _observe(self):
        self.obs[:, 0] = self.g - self.x
        self.obs[:, 1] = self.x

    def reset(self):
        self._reset(torch.ones(self.world_count, dtype=torch.bool))
        for t in (self.done, self.episode_return, self.episode_length):
            t.zero_()
        self._observe()
        return self.obs

    def step(self, actions=None):
        if actions is not None:
            self.actions.copy_(actions)
        # the counters of episodes that ended in the last step stayed readable until now
        new_episode = self.done.bool()
        self.episode_return[new_episode] = 0.0
        self.episode_length[new_episode] = 0
        a = self.actions[:, 0]
        self.x += 0.2 * a.clamp(-1, 1)
        err = (self.g - self.x).abs()
        self.terms[:, 0] = torch.exp(-2 * err)
        self.terms[:, 1] = -a.square()
        self.reward.copy_(self.terms[:, 0] + 0.1 * self.terms[:, 1])
        self.mpjpe.copy_(err)
        self.episode_return += self.reward
        self.episode_length += 1
        self.terminated.copy_((err > 3).int())
        self.truncated.copy_(((self.episode_length >= self.horizon) & (self.terminated == 0)).int())
        self.done.copy_(self.terminated | self.truncated)
        if self.record:
            self.history.append((self.reward.clone(), self.truncated.clone(), self.done.clone()))
        self._reset(self.done.bool())
        self._observe()
        return self.obs, self.reward, self.done


def small_config(**kw):
    base = dict(learning_rate=3e-3, steps_per_env=12, epochs=5, minibatches=4, actor_hidden=(32, 32),
                critic_hidden=(32, 32), action_std=0.3)
    base.update(kw)
    return PPOConfig(**base)


def test_gae_matches_hand_computed_three_step_episode():
    gamma, lam = 0.9, 0.8
    # world 0: the episode ends at step 1 (done), a new one starts at step 2; world 1: no done
    rewards = torch.tensor([[1.0, 1.0], [2.0, 1.0], [3.0, 1.0]])
    values = torch.tensor([[0.5, 0.0], [1.0, 0.0], [1.5, 0.0]])
    dones = torch.tensor([[0, 0], [1, 0], [0, 0]])
    last_values = torch.tensor([2.0, 1.0])
    adv, ret = compute_gae(rewards, values, dones, last_values, gamma, lam)
    # world 0: d2 = 3 + 0.9*2.0 - 1.5 = 3.3, A2 = 3.3
    #          d1 = 2 - 1.0 = 1.0 (done: no bootstrap), A1 = 1.0 (nothing flows back from step 2)
    #          d0 = 1 + 0.9*1.0 - 0.5 = 1.4, A0 = 1.4 + 0.72*1.0 = 2.12
    # world 1: d = 1, 1, 1 + 0.9*1.0 = 1.9; A2 = 1.9, A1 = 1 + 0.72*1.9 = 2.368, A0 = 1 + 0.72*2.368 = 2.70496
    expected_adv = torch.tensor([[2.12, 2.70496], [1.0, 2.368], [3.3, 1.9]])
    torch.testing.assert_close(adv, expected_adv)
    torch.testing.assert_close(ret, expected_adv + values)
    with pytest.raises(ValueError):
        compute_gae(rewards, values, dones, torch.zeros(3), gamma, lam)


def test_normalizer_statistics_equal_numpy_and_forward_clips():
    rng = np.random.default_rng(3)
    batches = [rng.normal(loc=[1.0, -4.0, 10.0], scale=[0.1, 2.0, 5.0], size=(n, 3)) for n in (7, 1, 50, 13)]
    norm = RunningNormalizer(3)
    for b in batches:
        norm.update(torch.tensor(b, dtype=torch.float32))
    allx = np.concatenate(batches).astype(np.float32).astype(np.float64)
    np.testing.assert_allclose(norm.mean.numpy(), allx.mean(0), rtol=1e-10)
    np.testing.assert_allclose(norm.var.numpy(), allx.var(0), rtol=1e-10)
    assert norm.count.item() == len(allx)
    x = torch.tensor(allx[:5], dtype=torch.float32)
    expected = (allx[:5] - allx.mean(0)) / np.sqrt(allx.var(0) + norm.eps)
    np.testing.assert_allclose(norm(x).numpy(), np.clip(expected, -5, 5), rtol=1e-5, atol=1e-5)
    far = torch.tensor([[1e6, -1e6, 10.0]])
    assert norm(far)[0, :2].tolist() == [5.0, -5.0]
    # round trip of the buffers
    other = RunningNormalizer(3)
    other.load_state_dict(norm.state_dict())
    torch.testing.assert_close(other(x), norm(x))


def test_every_config_field_has_a_docstring():
    tree = ast.parse(inspect.getsource(config_module))
    cls = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "PPOConfig")
    documented = set()
    for a, b in zip(cls.body[:-1], cls.body[1:]):
        if isinstance(a, ast.AnnAssign) and isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant):
            assert isinstance(b.value.value, str) and b.value.value.strip()
            documented.add(a.target.id)
    assert documented == {f.name for f in dataclasses.fields(PPOConfig)}
    cfg = PPOConfig()
    assert (cfg.learning_rate, cfg.action_std, cfg.desired_kl, cfg.steps_per_env, cfg.actor_hidden) == (
        1e-4, 0.1, 0.1, 16, (1024, 512))
    with pytest.raises(ValueError):
        PPOConfig(minibatches=0)


def test_actor_critic_shapes_and_fixed_std():
    torch.manual_seed(0)
    ac = ActorCritic(5, 3, small_config(action_std=0.05))
    obs = torch.randn(8, 5)
    actions, logp = ac.act(obs)
    assert actions.shape == (8, 3) and logp.shape == (8,) and ac.value(obs).shape == (8,)
    dist = ac.distribution(obs)
    torch.testing.assert_close(dist.stddev, torch.full((8, 3), 0.05))
    torch.testing.assert_close(dist.mean, ac.act_inference(obs))
    torch.testing.assert_close(logp, dist.log_prob(actions).sum(-1))
    assert "std" in dict(ac.named_buffers()) and all(p is not ac.std for p in ac.parameters())


def test_bf16_networks_stay_float32_on_cpu():
    """``bf16`` autocasts only CUDA inputs: on CPU the same weights give bit for bit the float32 outputs."""
    torch.manual_seed(0)
    plain = ActorCritic(5, 3, small_config())
    half = ActorCritic(5, 3, small_config(bf16=True))
    half.load_state_dict(plain.state_dict())
    obs = torch.randn(8, 5)
    torch.testing.assert_close(half.act_inference(obs), plain.act_inference(obs), rtol=0, atol=0)
    torch.testing.assert_close(half.value(obs), plain.value(obs), rtol=0, atol=0)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_bf16_networks_on_cuda_give_float32_outputs_near_the_float32_ones():
    """On CUDA the layers run in bfloat16: means and values come out float32, within bfloat16's precision of the
    float32 networks, and a rollout's stored log-probabilities are recomputed exactly by the same networks."""
    torch.manual_seed(0)
    plain = ActorCritic(5, 3, small_config()).cuda()
    half = ActorCritic(5, 3, small_config(bf16=True)).cuda()
    half.load_state_dict(plain.state_dict())
    obs = torch.randn(64, 5, device="cuda")
    mean = half.act_inference(obs)
    assert mean.dtype == torch.float32 and half.value(obs).dtype == torch.float32
    torch.testing.assert_close(mean, plain.act_inference(obs), rtol=2e-2, atol=2e-3)
    actions, logp = half.act(obs)
    torch.testing.assert_close(half.distribution(obs).log_prob(actions).sum(-1), logp)


def collect(env, ac, norm, cfg):
    """A plain rollout of ``cfg.steps_per_env`` steps into a new storage, with returns computed."""
    st = RolloutStorage(cfg.steps_per_env, env.world_count, env.observation_size, env.action_size, "cpu")
    with torch.no_grad():
        for _ in range(cfg.steps_per_env):
            norm.update(env.obs)
            obs = norm(env.obs)
            actions, logp = ac.act(obs)
            values = ac.value(obs)
            env.step(actions)
            st.add(obs, actions, logp, values, env.reward + cfg.gamma * values * env.truncated, env.done,
                   ac.act_inference(obs))
        st.compute_returns(ac.value(norm(env.obs)), cfg.gamma, cfg.lam)
    return st


def test_ppo_update_lowers_the_loss_on_the_rollout():
    torch.manual_seed(1)
    cfg = small_config(learning_rate=1e-3)
    env = ReachEnv(world_count=64, seed=1)
    env.reset()
    ac, norm = ActorCritic(2, 1, cfg), RunningNormalizer(2)
    ppo = PPO(ac, norm, cfg)
    st = collect(env, ac, norm, cfg)
    adv = st.advantages
    adv.sub_(adv.mean()).div_(adv.std() + 1e-8)
    full = next(st.minibatches(1, 1))
    with torch.no_grad():
        before = {k: v.item() for k, v in ppo.losses(full).items()}
    stats = ppo.update(st)
    with torch.no_grad():
        after = {k: v.item() for k, v in ppo.losses(full).items()}
    assert abs(before["surrogate_loss"]) < 1e-5 and before["approx_kl"] == pytest.approx(0.0, abs=1e-6)
    assert after["loss"] < before["loss"] - 0.05 * abs(before["loss"])
    assert after["surrogate_loss"] < -0.005
    assert after["value_loss"] < before["value_loss"]
    # fixed std: KL(old || new) = sum over dims of (mu_new - mu_old)^2 / (2 std^2)
    with torch.no_grad():
        kl = ((ac.act_inference(full.obs) - full.means).square().sum(-1) / (2 * cfg.action_std ** 2)).mean().item()
    assert after["approx_kl"] == pytest.approx(kl, rel=1e-4) and kl > 0
    assert set(stats) == {"value_loss", "surrogate_loss", "approx_kl", "clip_fraction", "explained_variance",
                          "learning_rate", "learning_rate_mean", "learning_rate_max"}
    assert all(math.isfinite(v) for v in stats.values()) and stats["approx_kl"] > 0


def test_adaptive_learning_rate_moves_with_kl():
    torch.manual_seed(2)
    cfg = small_config(learning_rate=1e-3, desired_kl=1e-9)
    env = ReachEnv(world_count=16, seed=2)
    env.reset()
    ac, norm = ActorCritic(2, 1, cfg), RunningNormalizer(2)
    ppo = PPO(ac, norm, cfg)
    stats = ppo.update(collect(env, ac, norm, cfg))
    assert stats["learning_rate"] < 1e-3
    assert ppo.optimizer.param_groups[0]["lr"] == stats["learning_rate"]
    # the first step ran at the starting rate (no KL yet), later ones at ever lower rates
    assert stats["learning_rate_max"] == 1e-3 > stats["learning_rate_mean"] > stats["learning_rate"]


def test_fixed_learning_rate_is_the_rate_of_every_step():
    torch.manual_seed(2)
    cfg = small_config(learning_rate=1e-3, desired_kl=None)
    env = ReachEnv(world_count=16, seed=2)
    env.reset()
    ac, norm = ActorCritic(2, 1, cfg), RunningNormalizer(2)
    stats = PPO(ac, norm, cfg).update(collect(env, ac, norm, cfg))
    assert stats["learning_rate"] == stats["learning_rate_max"] == 1e-3
    assert stats["learning_rate_mean"] == pytest.approx(1e-3, rel=1e-12)


def test_critic_only_update_leaves_the_actor_and_the_learning_rate():
    torch.manual_seed(3)
    cfg = small_config(learning_rate=1e-3, desired_kl=0.01)
    env = ReachEnv(world_count=32, seed=3)
    env.reset()
    ac, norm = ActorCritic(2, 1, cfg), RunningNormalizer(2)
    ppo = PPO(ac, norm, cfg)
    st = collect(env, ac, norm, cfg)
    full = next(st.minibatches(1, 1))
    actor = [p.detach().clone() for p in ac.actor.parameters()]
    critic = [p.detach().clone() for p in ac.critic.parameters()]
    with torch.no_grad():
        before = ppo.losses(full)["value_loss"].item()
    stats = ppo.update(st, train_actor=False)
    assert all(torch.equal(a, p) for a, p in zip(actor, ac.actor.parameters()))
    assert not any(torch.equal(c, p) for c, p in zip(critic, ac.critic.parameters()))
    assert stats["approx_kl"] == 0.0 and stats["learning_rate"] == 1e-3
    with torch.no_grad():
        assert ppo.losses(full)["value_loss"].item() < before


def test_runner_learns_the_reaching_task():
    torch.manual_seed(0)
    env = ReachEnv(world_count=64, seed=0)
    assert isinstance(env, VecEnv)
    runner = OnPolicyRunner(env, small_config(), "cpu")
    history = [runner.run_iteration() for _ in range(40)]
    first = np.mean([h["reward/reach"] for h in history[:3]])
    last = np.mean([h["reward/reach"] for h in history[-3:]])
    assert last > first + 0.15, (first, last)
    assert history[-1]["mpjpe_mm"] < history[0]["mpjpe_mm"]


def test_runner_stats_bootstrapping_extra_rewards_and_state_round_trip():
    torch.manual_seed(3)
    env = ReachEnv(world_count=8, horizon=3, seed=3, record=True)
    seen = []

    def bonus(obs_before, obs_after, done):
        seen.append((obs_before.clone(), obs_after.clone()))
        return torch.ones(obs_before.shape[0])

    cfg = small_config(steps_per_env=6, minibatches=2)
    runner = OnPolicyRunner(env, cfg, "cpu", extra_rewards=[("bonus", 0.5, bonus)])
    stats = runner.run_iteration()
    keys = {"iteration", "env_steps", "steps_per_s", "collect_s", "update_s", "reward/reach", "reward/effort", "reward/bonus", "reward/total",
            "episodes", "episode_return", "episode_length", "success_rate", "mpjpe_mm", "value_loss",
            "surrogate_loss", "approx_kl", "clip_fraction", "explained_variance", "learning_rate",
            "learning_rate_mean", "learning_rate_max"}
    assert set(stats) == keys
    assert all(math.isfinite(stats[k]) for k in keys)
    assert stats["iteration"] == 1 and stats["env_steps"] == 6 * 8
    # horizon 3, no termination within reach of |g - x| > 3: two full episodes per world, all truncated
    assert stats["episodes"] == 16 and stats["episode_length"] == 3 and stats["success_rate"] == 1.0
    # the bonus is masked on done worlds (steps 3 and 6 of each episode pair): 4 of 6 steps count
    assert stats["reward/bonus"] == pytest.approx(4 / 6)
    st = runner.storage
    for t, (reward, truncated, done) in enumerate(env.history):
        expected = reward + 0.5 * (1 - done.float()) + cfg.gamma * st.values[t] * truncated.float()
        torch.testing.assert_close(st.rewards[t], expected)
        torch.testing.assert_close(st.dones[t], done.float())
    # episode_return: env reward plus the weighted bonus of the episode's 3 steps
    env_returns = torch.stack([h[0] for h in env.history]).view(2, 3, 8).sum(1)
    assert stats["episode_return"] == pytest.approx(env_returns.mean().item() + 2 * 0.5, rel=1e-5)
    assert stats["reward/total"] == pytest.approx(torch.stack([h[0] for h in env.history]).mean().item() + 0.5 * 4 / 6,
                                                  rel=1e-5)

    buf = io.BytesIO()
    torch.save(runner.state_dict(), buf)
    buf.seek(0)
    state = torch.load(buf, weights_only=True)
    fresh = OnPolicyRunner(ReachEnv(world_count=8, horizon=3, seed=4), cfg, "cpu", extra_rewards=[("bonus", 0.5, bonus)])
    fresh.load_state_dict(state)
    assert (fresh.iteration, fresh.env_steps) == (1, 48)
    for a, b in zip(runner.actor_critic.state_dict().values(), fresh.actor_critic.state_dict().values()):
        torch.testing.assert_close(a, b)
    torch.testing.assert_close(fresh.normalizer.mean, runner.normalizer.mean)
    assert fresh.ppo.optimizer.state_dict()["state"].keys() == runner.ppo.optimizer.state_dict()["state"].keys()
    obs = torch.randn(4, 2)
    torch.testing.assert_close(fresh.act_inference(obs), runner.act_inference(obs))
    assert fresh.run_iteration()["iteration"] == 2


def test_runner_without_normalisation_and_duplicate_names():
    env = ReachEnv(world_count=4, seed=5)
    runner = OnPolicyRunner(env, small_config(normalize_obs=False, steps_per_env=4, minibatches=1), "cpu")
    assert runner.normalizer is None and runner.state_dict()["ppo"]["normalizer"] is None
    assert math.isfinite(runner.run_iteration()["value_loss"])
    with pytest.raises(ValueError):
        OnPolicyRunner(env, small_config(), "cpu", extra_rewards=[("reach", 1.0, lambda a, b, d: d)])
