"""Data-parallel training under torchrun (CPU, gloo, 2 processes): the helpers and a 2-iteration run."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp

from morph_warp.assets import asset_path
from morph_warp.pipeline.distributed import Distributed, merge_moments, tensor_digest
from morph_warp.rl.normalizer import RunningNormalizer

SAMPLE = str(asset_path("samples/run_in_circle_results.npy"))
WORLDS, STEPS, RANKS = 2, 4, 2
TINY = ["--worlds", str(WORLDS), "--ppo.steps-per-env", str(STEPS), "--ppo.minibatches", "2", "--ppo.epochs", "2",
        "--ppo.actor-hidden", "32", "32", "--ppo.critic-hidden", "32", "32", "--ppo.desired-kl", "0.01",
        "--vae.epochs", "1", "--vae.min-steps", "0", "--vae.hidden", "32", "--vae.latent-dim", "8",
        "--checkpoint-every", "1"]


def test_merge_moments_equals_numpy_on_the_union():
    rng = np.random.default_rng(0)
    a, b = rng.normal(1.0, 2.0, (7, 3)), rng.normal(-3.0, 0.5, (5, 3))
    t = lambda x: torch.tensor(x, dtype=torch.float64)  # noqa: E731
    count, mean, var = merge_moments(t(7.0), t(a.mean(0)), t(a.var(0)), t(5.0), t(b.mean(0)), t(b.var(0)))
    both = np.concatenate([a, b])
    assert float(count) == 12.0
    np.testing.assert_allclose(mean.numpy(), both.mean(0), rtol=1e-12)
    np.testing.assert_allclose(var.numpy(), both.var(0), rtol=1e-12)
    # an empty side leaves the other unchanged
    count, mean, var = merge_moments(t(0.0), t(np.zeros(3)), t(np.ones(3)), t(5.0), t(b.mean(0)), t(b.var(0)))
    np.testing.assert_allclose(mean.numpy(), b.mean(0), rtol=1e-12)
    np.testing.assert_allclose(var.numpy(), b.var(0), rtol=1e-12)


def test_single_process_context_is_the_identity(monkeypatch):
    monkeypatch.delenv("WORLD_SIZE", raising=False)
    ctx = Distributed.from_env("cpu")
    assert ctx.is_main and not ctx.active and ctx.world_size == 1
    w = torch.tensor([1, 2], dtype=torch.int32); ctx.sum_clip_counts(w)
    assert w.tolist() == [1, 2]
    assert ctx.reduce_stats({"a": 1.5}) == {"a": 1.5} and ctx.any_flags([True, False]) == [True, False]
    assert ctx.gather_digests([w]) == [tensor_digest([w])] != [tensor_digest([w + 1])]


def _helpers_worker(rank: int, world_size: int, port: int, result_dir: str) -> None:
    os.environ.update(RANK=str(rank), WORLD_SIZE=str(world_size), LOCAL_RANK=str(rank),
                      MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    ctx = Distributed.from_env("cpu")
    try:
        torch.manual_seed(rank)
        # normaliser: two steps of different per-rank batches
        norm = RunningNormalizer(3)
        batches = [torch.randn(4 + rank, 3) * (rank + 1) + rank for _ in range(2)]
        for x in batches:
            ctx.update_normalizer(norm, x)
        # gradients: rank r's gradient is r + 1 everywhere
        p = torch.nn.Parameter(torch.zeros(5))
        p.grad = torch.full((5,), float(rank + 1))
        ctx.average_gradients([p])
        # hard-negative counts: per-rank ended / failed episodes of 3 clips
        ended = torch.tensor([[5, 0, 2], [1, 3, 0]], dtype=torch.int32)[rank].clone()
        failed = torch.tensor([[4, 0, 0], [1, 2, 0]], dtype=torch.int32)[rank].clone()
        ctx.sum_clip_counts(ended, failed)
        after = torch.stack([ended, failed])
        stats = ctx.reduce_stats({"iteration": 3, "reward/total": float(rank), "steps_per_s": 10.0,
                                  "episodes": rank, "episode_length": 6.0 if rank else float("nan")})
        flags = ctx.any_flags([rank == 1, False])
        torch.save({"mean": norm.mean, "var": norm.var, "count": norm.count, "batches": batches, "grad": p.grad,
                    "weights": after, "stats": stats, "flags": flags}, Path(result_dir) / f"rank{rank}.pt")
    finally:
        ctx.close()


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_helpers_merge_exactly_across_two_gloo_processes(tmp_path):
    mp.spawn(_helpers_worker, args=(RANKS, _free_port(), str(tmp_path)), nprocs=RANKS, join=True)
    r = [torch.load(tmp_path / f"rank{i}.pt", weights_only=True) for i in range(RANKS)]
    for key in ("mean", "var", "count", "grad", "weights"):
        assert torch.equal(r[0][key], r[1][key]), key
    every = torch.cat([x for rank in r for x in rank["batches"]]).double().numpy()
    assert float(r[0]["count"]) == every.shape[0]
    np.testing.assert_allclose(r[0]["mean"].numpy(), every.mean(0), rtol=1e-10)
    np.testing.assert_allclose(r[0]["var"].numpy(), every.var(0), rtol=1e-10)
    assert r[0]["grad"].tolist() == [1.5] * 5
    assert r[0]["weights"].tolist() == [[6, 3, 2], [5, 2, 0]]  # ended and failed summed per clip
    stats = r[0]["stats"]
    assert stats["iteration"] == 3 and stats["reward/total"] == 0.5 and stats["steps_per_s"] == 20.0
    assert stats["episodes"] == 1 and stats["episode_length"] == 6.0  # rank 0 ended none: only rank 1's counts
    assert r[0]["flags"] == r[1]["flags"] == [True, False]


def _run(argv, cwd, nproc=None, timeout=300):
    env = {k: v for k, v in os.environ.items() if k not in ("RANK", "WORLD_SIZE", "LOCAL_RANK")}
    env["OMP_NUM_THREADS"] = "1"
    launcher = ([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", str(nproc)]
                if nproc else [sys.executable])
    proc = subprocess.run([*launcher, "-m", "morph_warp", "train", *argv], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc.stdout


def test_two_process_run_agrees_writes_once_and_resumes_on_one(tmp_path):
    out, cwd = tmp_path / "run", tmp_path / "cwd"
    cwd.mkdir()
    stdout = _run(["--motions", SAMPLE, "--out", str(out), "--iterations", "2", *TINY], cwd, nproc=RANKS)
    # rank 0 alone prints (one progress line per iteration) and writes; rank 1 writes nothing anywhere
    assert sum(line.startswith("it 1/2") for line in stdout.splitlines()) == 1, stdout
    assert sorted(p.name for p in out.iterdir()) == ["checkpoint.prev.pt", "checkpoint.pt", "curves.png",
                                                     "history.jsonl", "metrics.json"]
    assert list(cwd.iterdir()) == []
    metrics = json.loads((out / "metrics.json").read_text())
    digests = metrics["rank_state_digests"]
    assert len(digests) == RANKS and len(set(digests)) == 1, digests
    assert metrics["ranks"] == RANKS and metrics["worlds_all_ranks"] == RANKS * WORLDS
    history = [json.loads(line) for line in (out / "history.jsonl").read_text().splitlines()]
    assert [row["iteration"] for row in history] == [1, 2]
    assert [row["env_steps"] for row in history] == [k * RANKS * WORLDS * STEPS for k in (1, 2)]
    ckpt = torch.load(out / "checkpoint.pt", map_location="cpu", weights_only=True)
    assert ckpt["iteration"] == 2 and ckpt["env_steps"] == 2 * RANKS * WORLDS * STEPS
    count = float(ckpt["runner"]["ppo"]["normalizer"]["count"])
    assert count == 2 * RANKS * WORLDS * STEPS  # every rank's observations are in the normaliser

    # a single process continues the 2-process checkpoint
    _run(["--motions", SAMPLE, "--out", str(out), "--iterations", "3", "--resume"], cwd)
    history = [json.loads(line) for line in (out / "history.jsonl").read_text().splitlines()]
    assert [row["iteration"] for row in history] == [1, 2, 3]
    assert history[-1]["env_steps"] == 2 * RANKS * WORLDS * STEPS + WORLDS * STEPS
    resumed = torch.load(out / "checkpoint.pt", map_location="cpu", weights_only=True)
    assert float(resumed["runner"]["ppo"]["normalizer"]["count"]) == count + WORLDS * STEPS
    assert "ranks" not in json.loads((out / "metrics.json").read_text())
