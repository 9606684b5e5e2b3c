"""Motion VAE prior on CPU: training lowers the negative ELBO, the prior reward is bounded, masked and
prefers deltas of the training distribution, on the bundled sample's reference feature deltas."""

import io

import numpy as np
import pytest
import torch

from morph_warp.assets import asset_path
from morph_warp.kernels.imitation import observation_size
from morph_warp.motion.formats import read_motions
from morph_warp.prior import MotionVAE, PriorReward, VAEConfig, train_vae
from morph_warp.sim.features import pose_feature_slice, reference_feature_deltas
from morph_warp.sim.reference import build_reference

BODIES = 24
# a small network trains in about a second on CPU; the defaults are exercised in one test
SMALL = VAEConfig(epochs=100, batch_size=64, latent_dim=16, hidden=(128, 64), min_steps=0)


@pytest.fixture(scope="module")
def deltas() -> np.ndarray:
    motions = read_motions(asset_path("samples/run_in_circle_results.npy"))
    d = reference_feature_deltas(build_reference(motions, 30.0))
    assert d.shape[1] == BODIES * 9 and d.shape[0] > 100
    return d


@pytest.fixture(scope="module")
def trained(deltas):
    return train_vae(deltas, SMALL, device="cpu", seed=0)


def _random_like(d: np.ndarray, seed: int) -> torch.Tensor:
    """Independent Gaussian deltas with each feature's mean and std of ``d``: same scale, no pose structure."""
    rng = np.random.default_rng(seed)
    return torch.from_numpy((rng.normal(size=d.shape) * d.std(0) + d.mean(0)).astype(np.float32))


def _obs_pair(delta: torch.Tensor, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Observations before/after a step whose pose-feature columns differ by ``delta``, the rest arbitrary."""
    g = torch.Generator().manual_seed(seed)
    n = delta.shape[0]
    before = torch.randn(n, observation_size(BODIES), generator=g)
    after = torch.randn(n, observation_size(BODIES), generator=g)
    s = pose_feature_slice(BODIES)
    after[:, s] = before[:, s] + delta
    return before, after


def test_normalisation_buffers_are_the_training_statistics(deltas, trained):
    vae, _ = trained
    np.testing.assert_allclose(vae.mean.numpy(), deltas.mean(0), atol=1e-6)
    np.testing.assert_allclose(vae.std.numpy(), np.maximum(deltas.std(0), vae.min_std), rtol=1e-4)
    assert (vae.std >= vae.min_std).all()


def test_default_training_lowers_the_negative_elbo(deltas):
    cfg = VAEConfig()
    x = torch.from_numpy(deltas)
    untrained, none = train_vae(deltas, VAEConfig(epochs=0), seed=3)
    vae, history = train_vae(deltas, cfg, seed=3)
    # M < batch_size: one step per epoch, so min_steps sets the number of epochs
    assert none == [] and len(history) == cfg.min_steps and history[-1]["steps"] == cfg.min_steps
    with torch.no_grad():
        before, recon_before, _ = untrained.elbo_loss(x, cfg.beta)
        after, recon_after, kl_after = vae.elbo_loss(x, cfg.beta)
    assert after < 0.2 * before and recon_after < 0.2 * recon_before and kl_after > 0
    assert history[-1]["loss"] < history[0]["loss"]


def test_small_training_fits_and_history(deltas, trained):
    vae, history = trained
    x = torch.from_numpy(deltas)
    untrained, _ = train_vae(deltas, VAEConfig(**{**SMALL.__dict__, "epochs": 0}), seed=0)
    with torch.no_grad():
        before = untrained.elbo_loss(x, SMALL.beta)[0]
        after = vae.elbo_loss(x, SMALL.beta)[0]
    assert after < 0.2 * before
    steps_per_epoch = -(-deltas.shape[0] // SMALL.batch_size)
    assert [h["epoch"] for h in history] == list(range(1, SMALL.epochs + 1))
    assert history[-1]["steps"] == SMALL.epochs * steps_per_epoch
    assert all(np.isfinite([h["loss"], h["recon_loss"], h["kl"], h["seconds"]]).all() for h in history)
    np.testing.assert_allclose(history[-1]["loss"], history[-1]["recon_loss"] + SMALL.beta * history[-1]["kl"], rtol=1e-5)


def test_training_is_seeded_and_leaves_the_global_rng_alone(deltas):
    cfg = VAEConfig(epochs=2, batch_size=128, latent_dim=8, hidden=(32,))
    torch.manual_seed(123)
    expected = torch.rand(3)
    torch.manual_seed(123)
    a, ha = train_vae(deltas, cfg, seed=5)
    torch.testing.assert_close(torch.rand(3), expected)
    b, hb = train_vae(torch.from_numpy(deltas), cfg, seed=5)
    c, _ = train_vae(deltas, cfg, seed=6)
    for k, v in a.state_dict().items():
        torch.testing.assert_close(v, b.state_dict()[k])
    assert [h["loss"] for h in ha] == [h["loss"] for h in hb]
    assert not torch.equal(a.state_dict()["encoder.0.weight"], c.state_dict()["encoder.0.weight"])


def test_reconstruction_error_definition(deltas, trained):
    vae, _ = trained
    x = torch.from_numpy(deltas[:50])
    vae.train()  # the error decodes z = mu whatever the mode
    err = vae.reconstruction_error(x)
    vae.eval()
    recon, mu, logvar = vae(x)
    assert recon.shape == x.shape and mu.shape == logvar.shape == (50, SMALL.latent_dim)
    expected = ((recon - x) / vae.std).abs().mean(-1)
    torch.testing.assert_close(err, expected, rtol=1e-4, atol=1e-6)


def test_reward_is_bounded_masked_and_frozen(deltas, trained):
    vae, _ = trained
    reward = PriorReward(vae, pose_feature_slice(BODIES))
    assert not any(p.requires_grad for p in vae.parameters()) and not vae.training
    delta = torch.cat([torch.from_numpy(deltas[:8]), _random_like(deltas, 1)[:8], 50.0 * torch.randn(4, BODIES * 9)])
    before, after = _obs_pair(delta, seed=2)
    done = torch.zeros(20, dtype=torch.int32)
    done[[0, 9, 17]] = 1
    r = reward(before, after, done)
    assert r.shape == (20,) and r.dtype == torch.float32 and not r.requires_grad
    assert ((r >= 0) & (r <= 0.5)).all()
    assert (r[[0, 9, 17]] == 0).all()
    assert (r[1:16][done[1:16] == 0] > 0.2).all() and (r[16:] < 1e-3).all()  # huge deltas score ~0
    # a step that reconstructs perfectly would score 0.5; the error is the VAE's, of the slice's difference only
    torch.testing.assert_close(r[1:8], 1 - torch.sigmoid(vae.reconstruction_error(delta[1:8])))


def test_reward_prefers_the_training_distribution(deltas, trained):
    vae, _ = trained
    reward = PriorReward(vae, pose_feature_slice(BODIES))
    n = deltas.shape[0]
    not_done = torch.zeros(n, dtype=torch.int32)
    on_data = reward(*_obs_pair(torch.from_numpy(deltas), seed=3), not_done)
    off_data = reward(*_obs_pair(_random_like(deltas, 4), seed=4), not_done)
    assert on_data.mean() > off_data.mean() + 0.1
    assert on_data.mean() > 0.4 and off_data.mean() < 0.35


def test_reward_rejects_a_slice_of_the_wrong_width(trained):
    vae, _ = trained
    with pytest.raises(ValueError, match="input_dim"):
        PriorReward(vae, slice(0, BODIES * 9 - 1))
    with pytest.raises(ValueError):
        PriorReward(vae, slice(10, None))


def test_state_dict_round_trip_with_weights_only(deltas, trained):
    vae, _ = trained
    buf = io.BytesIO()
    torch.save(vae.state_dict(), buf)
    buf.seek(0)
    loaded = MotionVAE.from_state_dict(torch.load(buf, weights_only=True))
    assert (loaded.input_dim, loaded.latent_dim, loaded.hidden) == (vae.input_dim, vae.latent_dim, vae.hidden)
    x = torch.from_numpy(deltas[:32])
    torch.testing.assert_close(loaded.reconstruction_error(x), vae.reconstruction_error(x))


def test_bad_training_input_is_refused():
    with pytest.raises(ValueError, match="NaN"):
        train_vae(np.full((4, 9), np.nan, np.float32), VAEConfig(epochs=1))
    with pytest.raises(ValueError, match="deltas"):
        train_vae(np.zeros((0, 9), np.float32), VAEConfig(epochs=1))
