"""Data-parallel training over processes started by ``torchrun`` (PyTorch's own launcher and rendezvous).

``torchrun --nproc-per-node N -m morph_warp train ...`` starts N processes (ranks); multi-node runs
use torchrun's rendezvous (``--nnodes``, ``--rdzv-backend c10d``, ``--rdzv-endpoint host:port``).
:meth:`Distributed.from_env` reads the variables torchrun sets (``RANK``, ``WORLD_SIZE``,
``LOCAL_RANK``, ``MASTER_ADDR``/``MASTER_PORT``) and calls ``torch.distributed.init_process_group``
with the ``nccl`` backend for CUDA devices and ``gloo`` for the CPU. Without them (or with
``WORLD_SIZE=1``) nothing is initialised and every helper is the identity, so a single process
trains exactly as before.

What each rank owns and what is synchronised:

- **Simulation**: every rank builds its own ``--worlds`` Newton worlds on its own device
  (``cuda:LOCAL_RANK`` when ``--device`` is a CUDA device, whatever its index; ``cpu`` otherwise)
  and samples clips with its own env seed (the run seed + rank). Its action noise and minibatch
  shuffles use the torch seed run seed + rank.
- **Parameters**: rank 0's initial actor-critic, observation normaliser and Motion VAE are
  broadcast to all ranks; afterwards every gradient is averaged over the ranks (an explicit
  all-reduce of the flattened gradients, after ``backward`` and before gradient clipping), so every
  rank takes the same Adam step and the parameters stay identical bit for bit.
- **Observation normaliser**: every step, each rank's batch moments (count, mean, population variance)
  are gathered and merged exactly with Chan et al.'s parallel formula (:func:`merge_moments`) into one
  update, the same as one process normalising all ranks' observations of that step together.
- **Hard-negative weights**: after every iteration each clip's counts of ended and failed episodes are
  summed over the ranks, and every rank moves its weights with the summed counts
  (``kernels/sampling.update_weights``), exactly as one process holding all worlds would.
- **Adaptive learning rate** (``--ppo.desired-kl``): driven by the KL of each minibatch averaged over
  the ranks, so every rank keeps the same learning rate.
- **Stopping**: Ctrl-C/SIGTERM on any rank and the ``--minutes`` deadline are or-reduced after every
  iteration, so all ranks stop after the same iteration.
- **Outputs**: rank 0 alone writes the checkpoint, history, curves, metrics and rerun recording and
  prints progress; the logged statistics are reduced over the ranks (:meth:`Distributed.reduce_stats`).
  The checkpoint holds rank 0's weights, normaliser and hard-negative weights, which equal every
  rank's, so it does not depend on the world size: resume works with any number of processes (every
  rank reads ``OUT/checkpoint.pt``, so on several nodes ``--out`` must be on a shared filesystem).

Effective batch and learning rate: one iteration collects ``worlds x steps_per_env x ranks``
transitions. Each rank keeps ``--ppo.minibatches`` minibatches of its own rollout, so a minibatch
step averages gradients over ``ranks x (worlds x steps_per_env / minibatches)`` samples: the global
minibatch grows with the ranks, the number of optimiser steps per iteration does not, and the
learning rate is left unchanged (averaged gradients have the same scale; their variance drops).
Advantages are normalised per rank over its own rollout.
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass
from typing import Iterable, Sequence

import torch

# statistics weighted by the episodes that ended on each rank when reduced
EPISODE_KEYS = ("episode_return", "episode_length", "success_rate")
# statistics summed over the ranks when reduced (the others are averaged)
SUMMED_KEYS = ("steps_per_s", "episodes")


def merge_moments(count_a: torch.Tensor, mean_a: torch.Tensor, var_a: torch.Tensor,
                  count_b: torch.Tensor, mean_b: torch.Tensor, var_b: torch.Tensor):
    """Moments of the union of two sample sets (Chan, Golub and LeVeque's parallel formula).

    Args:
        count_a, count_b: () sample counts (float64 tensors; either may be 0).
        mean_a, mean_b: (D,) means of the two sets.
        var_a, var_b: (D,) population variances (ddof=0) of the two sets.

    Returns:
        (count, mean, var) of the union, same dtypes; (count_a, mean_a, var_a) when count_b is 0.
    """
    total = count_a + count_b
    if float(total) == 0.0:
        return total, mean_a, var_a
    # difference of the two means
    delta = mean_b - mean_a
    # union mean: set a's mean moved towards set b's by b's share of the samples
    mean = mean_a + delta * (count_b / total)
    # union sum of squared deviations: both sets' own plus the between-means term
    m2 = var_a * count_a + var_b * count_b + delta.square() * (count_a * count_b / total)
    return total, mean, m2 / total


def tensor_digest(tensors: Iterable[torch.Tensor]) -> str:
    """SHA-256 (hex) of the bytes of ``tensors`` in order (moved to the CPU, made contiguous)."""
    h = hashlib.sha256()
    for t in tensors:
        t = t.detach().to("cpu").contiguous()
        h.update(str((tuple(t.shape), str(t.dtype))).encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


@dataclass
class Distributed:
    """This process's place in a ``torchrun`` job; every method is a collective all ranks must call.

    Attributes:
        rank: global rank (0 .. world_size-1); ``local_rank`` its index on its node.
        world_size: number of processes.
        device: this rank's device string (``cuda:LOCAL_RANK`` or ``cpu``).
        owns_group: True when :meth:`from_env` created the process group (``close`` destroys it).
    """

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: str = "cpu"
    owns_group: bool = False

    @classmethod
    def from_env(cls, device: str) -> "Distributed":
        """Join the torchrun job described by the environment, or a single-process context.

        Args:
            device: the requested ``--device``; with WORLD_SIZE > 1 a CUDA device becomes ``cuda:LOCAL_RANK``.

        Raises:
            RuntimeError: WORLD_SIZE > 1 without RANK (not started by torchrun) or the group cannot form.
        """
        world_size = int(os.environ.get("WORLD_SIZE", "1"))
        if world_size <= 1:
            return cls(device=str(device))
        import torch.distributed as dist

        if "RANK" not in os.environ:
            raise RuntimeError("WORLD_SIZE > 1 but RANK is not set: start multi-process training with torchrun")
        rank = int(os.environ["RANK"])
        local_rank = int(os.environ.get("LOCAL_RANK", rank))
        cuda = str(device).startswith("cuda")
        if cuda:
            device = f"cuda:{local_rank}"
            torch.cuda.set_device(local_rank)
        owns = False
        if not dist.is_initialized():
            dist.init_process_group(backend="nccl" if cuda else "gloo", rank=rank, world_size=world_size)
            owns = True
        return cls(rank=rank, world_size=world_size, local_rank=local_rank, device=str(device), owns_group=owns)

    # ------------------------------------------------------------------ basics
    @property
    def is_main(self) -> bool:
        """True on rank 0 (the rank that writes files and prints)."""
        return self.rank == 0

    @property
    def active(self) -> bool:
        """True when there is more than one rank."""
        return self.world_size > 1

    def _comm(self, t: torch.Tensor) -> torch.Tensor:
        """``t`` on the device the backend communicates on (the rank's CUDA device for nccl)."""
        return t.to(self.device) if self.device.startswith("cuda") else t.to("cpu")

    def barrier(self) -> None:
        """Wait until every rank gets here."""
        if self.active:
            import torch.distributed as dist

            dist.barrier()

    def close(self) -> None:
        """Destroy the process group this context created (nothing otherwise)."""
        if self.owns_group:
            import torch.distributed as dist

            if dist.is_initialized():
                dist.destroy_process_group()
            self.owns_group = False

    # ------------------------------------------------------------------ parameters and gradients
    @torch.no_grad()
    def broadcast_module(self, module: torch.nn.Module) -> None:
        """Overwrite ``module``'s parameters and buffers with rank 0's, in place."""
        if not self.active:
            return
        import torch.distributed as dist

        for t in [*module.parameters(), *module.buffers()]:
            buf = self._comm(t.detach().clone())
            dist.broadcast(buf, src=0)
            t.copy_(buf.to(t.device))

    @torch.no_grad()
    def average_gradients(self, params: Sequence[torch.nn.Parameter]) -> None:
        """Replace every ``p.grad`` by its mean over the ranks (a missing grad counts as zeros)."""
        if not self.active:
            return
        import torch.distributed as dist

        params = list(params)
        for p in params:
            if p.grad is None:
                p.grad = torch.zeros_like(p)
        flat = self._comm(torch.cat([p.grad.reshape(-1) for p in params]))
        dist.all_reduce(flat, op=dist.ReduceOp.SUM)
        flat /= self.world_size
        offset = 0
        for p in params:
            n = p.grad.numel()
            p.grad.copy_(flat[offset:offset + n].view_as(p.grad).to(p.grad.device))
            offset += n

    def mean(self, value: torch.Tensor) -> torch.Tensor:
        """Mean over the ranks of the tensor ``value`` (any shape), on ``value``'s device."""
        if not self.active:
            return value
        import torch.distributed as dist

        buf = self._comm(value.detach().clone())
        dist.all_reduce(buf, op=dist.ReduceOp.SUM)
        return (buf / self.world_size).to(value.device)

    # ------------------------------------------------------------------ observation normaliser
    @torch.no_grad()
    def update_normalizer(self, normalizer, x: torch.Tensor) -> None:
        """Fold every rank's samples ``x`` (N_r, D) of this step into ``normalizer`` (a ``RunningNormalizer``).

        Each rank's batch moments are gathered and merged in rank order with :func:`merge_moments`, then
        merged into the running statistics, so all ranks end with the same mean, var and count, equal
        (up to float64 rounding) to one ``normalizer.update`` on the concatenation of all ranks' ``x``.
        """
        if not self.active:
            normalizer.update(x)
            return
        import torch.distributed as dist

        if x.ndim != 2 or x.shape[1] != normalizer.dim:
            raise ValueError(f"expected (N, {normalizer.dim}) samples, got {tuple(x.shape)}")
        x = x.to(normalizer.mean.device, torch.float64)
        n = x.shape[0]
        dim = normalizer.dim
        local = torch.zeros(2 * dim + 1, dtype=torch.float64, device=x.device)
        local[0] = n
        if n:
            local[1:1 + dim] = x.mean(0)
            local[1 + dim:] = x.var(0, unbiased=False)
        local = self._comm(local)
        gathered = [torch.empty_like(local) for _ in range(self.world_size)]
        dist.all_gather(gathered, local)
        rows = torch.stack(gathered).to(normalizer.mean.device)
        count, mean, var = rows[0, 0], rows[0, 1:1 + dim], rows[0, 1 + dim:]
        for r in range(1, self.world_size):
            count, mean, var = merge_moments(count, mean, var, rows[r, 0], rows[r, 1:1 + dim], rows[r, 1 + dim:])
        total, new_mean, new_var = merge_moments(normalizer.count, normalizer.mean, normalizer.var, count, mean, var)
        normalizer.mean.copy_(new_mean)
        normalizer.var.copy_(new_var)
        normalizer.count.copy_(total)

    # ------------------------------------------------------------------ hard-negative weights
    @torch.no_grad()
    def sum_clip_counts(self, *counts: torch.Tensor) -> None:
        """Sum per-clip episode counts over the ranks, in place (every rank then updates the same weights).

        Args:
            counts: (C,) int32 tensors (the env's ``clip_ended`` and ``clip_failed`` views).
        """
        if not self.active:
            return
        import torch.distributed as dist

        buf = self._comm(torch.stack([c.to(torch.float64) for c in counts]))
        dist.all_reduce(buf, op=dist.ReduceOp.SUM)
        for c, total in zip(counts, buf.to(counts[0].device)):
            c.copy_(total.round().to(c.dtype))

    # ------------------------------------------------------------------ control flow and logging
    def any_flags(self, flags: Sequence[bool]) -> list[bool]:
        """Element-wise logical or of ``flags`` over the ranks."""
        if not self.active:
            return [bool(f) for f in flags]
        import torch.distributed as dist

        buf = self._comm(torch.tensor([float(bool(f)) for f in flags], dtype=torch.float64))
        dist.all_reduce(buf, op=dist.ReduceOp.MAX)
        return [bool(v) for v in buf.tolist()]

    def sum_int(self, value: int) -> int:
        """Sum of the integer ``value`` over the ranks."""
        if not self.active:
            return int(value)
        import torch.distributed as dist

        buf = self._comm(torch.tensor([int(value)], dtype=torch.int64))
        dist.all_reduce(buf, op=dist.ReduceOp.SUM)
        return int(buf.item())

    def reduce_stats(self, stats: dict) -> dict:
        """Statistics of one iteration over all ranks (every rank passes the same keys).

        Numbers are averaged over the ranks, except ``steps_per_s`` and ``episodes`` (summed: the whole
        job's throughput and ended episodes) and ``episode_return``, ``episode_length``,
        ``success_rate`` (means over all ranks' ended episodes: weighted by each rank's ``episodes``;
        nan when none ended anywhere). ``iteration`` and non-numbers are rank 0's; ``env_steps`` is
        left to the caller. Returns a new dict.
        """
        if not self.active:
            return dict(stats)
        import torch.distributed as dist

        keys = [k for k, v in stats.items() if isinstance(v, (int, float)) and not isinstance(v, bool)
                and k not in ("iteration", "env_steps")]
        episodes = float(stats.get("episodes", 0) or 0)
        values = []
        for k in keys:
            v = float(stats[k])
            if k in EPISODE_KEYS:
                values.append(v * episodes if episodes and math.isfinite(v) else 0.0)
            else:
                values.append(v)
        buf = self._comm(torch.tensor(values + [episodes], dtype=torch.float64))
        dist.all_reduce(buf, op=dist.ReduceOp.SUM)
        sums = buf.tolist()
        total_episodes = sums[-1]
        out = dict(stats)
        for k, s in zip(keys, sums[:-1]):
            if k in EPISODE_KEYS:
                out[k] = s / total_episodes if total_episodes else math.nan
            elif k in SUMMED_KEYS:
                out[k] = int(s) if isinstance(stats[k], int) else s
            else:
                out[k] = s / self.world_size
        return out

    def gather_digests(self, tensors: Iterable[torch.Tensor]) -> list[str]:
        """:func:`tensor_digest` of ``tensors`` on every rank, in rank order (identical states give equal digests)."""
        digest = tensor_digest(tensors)
        if not self.active:
            return [digest]
        import torch.distributed as dist

        out: list = [None] * self.world_size
        dist.all_gather_object(out, digest)
        return [str(d) for d in out]
