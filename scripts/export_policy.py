"""Slim a training checkpoint into a policy file for refinement (e.g. the bundled default).

    python scripts/export_policy.py RUN/checkpoint.pt assets/default_policy.pt

Keeps what refinement reads: the actor's weights, the observation normaliser, the configs, the
versions and the hard-negative weights (a record of which clips were hard). Drops the optimiser state,
the critic, the Motion VAE and the torch RNG state (about 85% of a checkpoint), so the file cannot
resume training: ``morph_warp.pipeline.policy.load_policy`` reads it like a checkpoint.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from morph_warp.atomic import atomic_path


def export(src: Path, dst: Path) -> dict:
    ckpt = torch.load(src, map_location="cpu", weights_only=True)
    ppo = ckpt["runner"]["ppo"]
    ppo.pop("optimizer", None)
    ppo["actor_critic"] = {k: v for k, v in ppo["actor_critic"].items() if not k.startswith("critic.")}
    ckpt.pop("vae", None)
    ckpt.pop("torch_rng", None)
    ckpt["exported_from"] = {"iteration": ckpt.get("iteration"), "env_steps": ckpt.get("env_steps")}
    with atomic_path(dst) as tmp:
        torch.save(ckpt, tmp)
    return ckpt


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoint", type=Path, help="a checkpoint.pt written by morph-warp train")
    p.add_argument("out", type=Path, help="where to write the policy file")
    args = p.parse_args()
    ckpt = export(args.checkpoint, args.out)
    print(f"wrote {args.out} ({args.out.stat().st_size / 2**20:.1f} MiB, iteration {ckpt.get('iteration')})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
