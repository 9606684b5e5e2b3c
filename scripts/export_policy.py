"""Slim a training checkpoint into a policy file for refinement (e.g. the bundled default).

    python scripts/export_policy.py RUN/checkpoint.pt assets/default_policy.pt --rename runs/main=RUN --rename .dev/data/=data/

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


def rename_prefixes(value, renames: list[tuple[str, str]]):
    """``value`` (nested dicts, lists, strings) with every string starting with an OLD prefix of ``renames``
    starting with its NEW one instead (the first match; other values unchanged)."""
    if isinstance(value, dict):
        return {k: rename_prefixes(v, renames) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(rename_prefixes(v, renames) for v in value)
    if isinstance(value, str):
        for old, new in renames:
            if value.startswith(old):
                return new + value[len(old):]
    return value


def export(src: Path, dst: Path, renames: list[tuple[str, str]] = ()) -> dict:
    """Write the slim policy file of checkpoint ``src`` to ``dst`` (atomically); ``renames`` (OLD, NEW) path
    prefixes are rewritten in the recorded run config (its motion paths and output directory), so that a
    shipped file names no directory of the machine it was trained on."""
    ckpt = torch.load(src, map_location="cpu", weights_only=True)
    if "config" in ckpt:
        ckpt["config"] = rename_prefixes(ckpt["config"], list(renames))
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
    p.add_argument("--rename", action="append", default=[], metavar="OLD=NEW",
                   help="rewrite paths starting with OLD to start with NEW in the recorded run config (repeatable)")
    args = p.parse_args()
    renames = []
    for item in args.rename:
        old, sep, new = item.partition("=")
        if not sep or not old:
            p.error(f"--rename wants OLD=NEW, got {item!r}")
        renames.append((old, new))
    ckpt = export(args.checkpoint, args.out, renames)
    print(f"wrote {args.out} ({args.out.stat().st_size / 2**20:.1f} MiB, iteration {ckpt.get('iteration')})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
