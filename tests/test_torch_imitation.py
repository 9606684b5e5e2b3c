"""The torch baseline of the kernel benchmark (benchmarks/torch_imitation.py) equals the numpy twins
of the fused imitation kernels on random data, so the benchmark compares the kernels with a correct
implementation of the same computation."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import torch

from morph_warp.kernels import imitation as K

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "torch_imitation.py"
_spec = importlib.util.spec_from_file_location("torch_imitation", _PATH)
T = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(T)

N, B, F = 9, 24, 30
LAYOUT = (7 + 69, 6 + 69, 7, 6)  # coords per world, dofs per world, first hinge coord, first hinge dof
K_GAINS = (0.3, 100.0, 0.1, 0.1)  # k_rot, k_pos, k_vel, k_angvel
MAX_MPJPE = 1.0


def _unit(q):
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(11)
    cpw, dpw = LAYOUT[:2]
    ref_pos = (rng.normal(size=(F * B, 3)) * 0.3 + [0.0, 0.0, 0.9]).astype(np.float32)
    frame = rng.integers(0, F - 1, size=N).astype(np.int32)
    clip_last = np.minimum(frame + rng.integers(0, 3, size=N), F - 1).astype(np.int32)
    # simulated positions near the reference, a few worlds far from it (MPJPE over MAX_MPJPE: terminated)
    scale = np.where(np.arange(N) % 3 == 0, 1.5, 0.2)[:, None, None]
    pos = ref_pos.reshape(F, B, 3)[frame] + scale * rng.normal(size=(N, B, 3))
    body_q = np.concatenate([pos.reshape(N * B, 3), _unit(rng.normal(size=(N * B, 4)))], -1).astype(np.float32)
    ke = rng.uniform(100, 1000, size=N * dpw).astype(np.float32)
    return dict(
        body_q=body_q,
        body_qd=rng.normal(size=(N * B, 6)).astype(np.float32),
        body_com=(0.05 * rng.normal(size=(N * B, 3))).astype(np.float32),
        ref=(ref_pos, _unit(rng.normal(size=(F * B, 4))).astype(np.float32),
             rng.normal(size=(F * B, 3)).astype(np.float32), rng.normal(size=(F * B, 3)).astype(np.float32)),
        frame=frame,
        clip_last=clip_last,
        joints=tuple(rng.normal(size=s).astype(np.float32) for s in ((N * cpw,), (N * dpw,), (N * cpw,), (N * dpw,))),
        ke=ke,
        kd=(ke / 10).astype(np.float32),
    )


def _torch_args(d):
    t = torch.from_numpy
    return dict(body_q=t(d["body_q"]), body_qd=t(d["body_qd"]), body_com=t(d["body_com"]),
                ref=tuple(t(a) for a in d["ref"]), frame=t(d["frame"]), clip_last=t(d["clip_last"]),
                joints=tuple(t(a) for a in d["joints"]), gains=(t(d["ke"]), t(d["kd"]), *K_GAINS))


def _reward_expect(d):
    return K.reward_numpy(d["body_q"], d["body_qd"], d["body_com"], d["joints"], d["ref"], d["frame"], d["clip_last"],
                          B, LAYOUT, (d["ke"], d["kd"], *K_GAINS), MAX_MPJPE)


def _reward_torch(a):
    return T.reward_torch(a["body_q"], a["body_qd"], a["body_com"], a["joints"], a["ref"], a["frame"],
                          a["clip_last"], B, LAYOUT, a["gains"], MAX_MPJPE)


def test_observation_equals_numpy(data):
    a = _torch_args(data)
    obs = T.observation_torch(a["body_q"], a["body_qd"], a["body_com"], a["ref"], a["frame"], a["clip_last"], B)
    expect = K.observation_numpy(data["body_q"], data["body_qd"], data["body_com"], data["ref"], data["frame"],
                                 data["clip_last"], B)
    assert obs.dtype == torch.float32 and obs.shape == (N, K.observation_size(B))
    np.testing.assert_allclose(obs.numpy(), expect, rtol=1e-4, atol=1e-4)


def test_reward_equals_numpy(data):
    terms, mpjpe, term, trunc = _reward_torch(_torch_args(data))
    e_terms, e_mpjpe, e_term, e_trunc = _reward_expect(data)
    assert 0 < e_term.sum() < N, "the data should terminate some worlds and not others"
    near = np.arange(N) % 3 != 0
    assert np.all(e_terms[near, :4] > 1e-6), "exp terms of the near worlds should be informative, not underflowed"
    np.testing.assert_allclose(terms.numpy(), e_terms, rtol=2e-4, atol=1e-5)
    np.testing.assert_allclose(mpjpe.numpy(), e_mpjpe, rtol=1e-5)
    assert term.dtype == torch.int32 and trunc.dtype == torch.int32
    np.testing.assert_array_equal(term.numpy(), e_term)
    np.testing.assert_array_equal(trunc.numpy(), e_trunc)


def test_together_equals_separate(data):
    a = _torch_args(data)
    obs, reward = T.imitation_torch(a["body_q"], a["body_qd"], a["body_com"], a["joints"], a["ref"], a["frame"],
                                    a["clip_last"], B, LAYOUT, a["gains"], MAX_MPJPE)
    alone = T.observation_torch(a["body_q"], a["body_qd"], a["body_com"], a["ref"], a["frame"], a["clip_last"], B)
    torch.testing.assert_close(obs, alone, rtol=0, atol=0)
    for got, want in zip(reward, _reward_torch(a)):
        torch.testing.assert_close(got, want, rtol=0, atol=0)


def test_non_finite_world_gets_the_kernel_fallback(data):
    d = dict(data)
    d["body_q"] = data["body_q"].copy()
    d["body_q"][1 * B + 5, 0] = np.nan  # world 1, body 5: position not finite
    terms, mpjpe, term, trunc = _reward_torch(_torch_args(d))
    assert torch.equal(terms[1], torch.zeros(5))
    assert mpjpe[1].item() == 2.0 * MAX_MPJPE and term[1].item() == 1 and trunc[1].item() == 0
    keep = [w for w in range(N) if w != 1]
    e_terms, e_mpjpe, e_term, _ = _reward_expect(data)
    np.testing.assert_allclose(terms.numpy()[keep], e_terms[keep], rtol=2e-4, atol=1e-5)
    np.testing.assert_array_equal(term.numpy()[keep], e_term[keep])
