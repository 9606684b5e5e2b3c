"""Does a policy help, and where? Episode lengths from random reference-state starts, with the policy's mean
action against zero residual actions (PD onto the reference), per set of clips.

    python benchmarks/survival.py --checkpoint assets/default_policy.pt --set shared=DATA/mdm_dance,DATA/mdm_text \
        --set walks=WALKS/clips --set held=HELD/clips --device cpu

For each set and each controller, ``--worlds`` worlds run ``--steps`` policy steps in the policy's own env
config (training's resets: random clip, random start frame, auto reset; hard-negative sampling off), with
the same env seed for both controllers. Every episode that ends by termination counts with its length in
policy steps; episodes that reach their clip's end are counted apart (they say nothing about falling and are
shorter the later they start). A policy that has learnt something about a set keeps its episodes longer than
zero actions do. With ``--from-start`` each controller also simulates every clip of each set from its first frame,
as refine does (``pipeline.evaluate.evaluate_clips``): clips completed and the share of the clips' frames survived
(``eval/survived``). Writes ``benchmarks/results/<--name>.json`` and prints a table.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import _report  # noqa: E402


def episode_lengths(env, act, steps: int) -> tuple[list[int], int]:
    """Run ``steps`` policy steps of ``env`` (auto reset) with ``act(obs) -> actions``; returns the lengths (policy
    steps) of the episodes that ended by termination and the number that ended at their clip's end."""
    obs = env.reset()
    lengths, ended = [], 0
    for _ in range(steps):
        obs, _, done = env.step(act(obs))
        done = done.cpu().numpy().astype(bool)
        terminated = env.terminated.cpu().numpy().astype(bool)
        lengths += env.episode_length.cpu().numpy()[done & terminated].tolist()
        ended += int((done & ~terminated).sum())
    return lengths, ended


def zero_action_policy(policy):
    """A copy of ``policy`` whose mean action is 0 for every observation (its actor's last layer zeroed): PD onto the
    reference, run through the same code as the policy."""
    import torch

    zero = copy.deepcopy(policy)
    last = [m for m in zero.actor_critic.actor.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.zero_()
    return zero


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", required=True, help="policy checkpoint (training checkpoint or exported policy)")
    _report.add_set_argument(ap)
    ap.add_argument("--device", default="cpu", help="simulation and policy device (default cpu)")
    ap.add_argument("--worlds", type=int, default=64, help="parallel worlds (default 64)")
    ap.add_argument("--steps", type=int, default=150, help="policy steps per controller and set (default 150: 5 s)")
    ap.add_argument("--seed", type=int, default=5, help="env seed (clip and start-frame draws; default 5)")
    ap.add_argument("--name", default="survival", help="results file benchmarks/results/NAME.json")
    ap.add_argument("--env", action="append", default=[], metavar="FIELD=VALUE",
                    help="override a field of the policy's env config (JSON value, e.g. ground_reference=true); repeatable")
    ap.add_argument("--from-start", action="store_true",
                    help="also simulate every clip from its first frame with each controller, as refine does "
                         "(clips completed, share of frames survived; slow on CPU for large sets)")
    args = ap.parse_args()

    import torch
    import warp as wp

    from morph_warp.cli.common import expand_inputs
    from morph_warp.pipeline.evaluate import evaluate_clips
    from morph_warp.pipeline.policy import load_policy
    from morph_warp.pipeline.train import load_motions
    from morph_warp.sim.env import ImitationEnv
    from morph_warp.sim.reference import build_reference

    wp.config.log_level = wp.LOG_WARNING
    policy = load_policy(args.checkpoint, device=args.device)
    overrides = {k: json.loads(v) for k, _, v in (item.partition("=") for item in args.env)}
    # the overrides reach the from-frame-0 simulations through the policies' env config, and the random starts' too
    start_policy = dataclasses.replace(policy, env_config=dataclasses.replace(policy.env_config, **overrides))
    zero_policy = zero_action_policy(start_policy) if args.from_start else None
    cfg = dataclasses.replace(start_policy.env_config, world_count=args.worlds, hard_negative=False, random_start=True,
                              auto_reset=True, seed=args.seed)
    rows, records = [], []
    for name, paths in args.set:
        motions = load_motions([str(p) for p in expand_inputs(paths)], max_tilt_deg=policy.max_tilt_deg)
        reference = build_reference(motions, cfg.control_hz)
        record = {"set": name, "paths": paths, "clips": reference.clip_count}
        for who in ("zero", "policy"):
            env = ImitationEnv(reference, cfg, device=args.device)
            zeros = torch.zeros((args.worlds, env.actions.shape[1]), device=env.actions.device)
            act = policy.act if who == "policy" else (lambda obs: zeros)
            with torch.no_grad():
                lengths, ended = episode_lengths(env, act, args.steps)
            record[who] = {"terminated_episodes": len(lengths), "mean_length_steps": float(np.mean(lengths)) if lengths else None,
                           "median_length_steps": float(np.median(lengths)) if lengths else None, "clip_end_episodes": ended}
            if args.from_start:
                ev = evaluate_clips(reference, start_policy if who == "policy" else zero_policy, device=args.device,
                                    batch=args.worlds, seed=args.seed)
                record[who]["from_start"] = {k.removeprefix("eval/"): v for k, v in ev.items()}
        z, p = record["zero"]["mean_length_steps"], record["policy"]["mean_length_steps"]
        record["policy_over_zero"] = p / z if z and p else None
        records.append(record)
        row = [name, reference.clip_count, z, p, record["policy_over_zero"],
               record["zero"]["terminated_episodes"], record["policy"]["terminated_episodes"]]
        if args.from_start:
            row += [f"{record[who]['from_start']['completed']:.2f} / {record[who]['from_start']['survived']:.3f}"
                    for who in ("zero", "policy")]
        rows.append(row)
    head = ["set", "clips", "zero: mean length", "policy: mean length", "ratio", "zero: falls", "policy: falls"]
    if args.from_start:
        head += ["zero from frame 0: completed / survived", "policy from frame 0: completed / survived"]
    _report.print_table(head, rows)
    payload = {"benchmark": "survival", **_report.environment(args.device),
               "settings": {"checkpoint": Path(args.checkpoint).name, "worlds": args.worlds, "steps": args.steps,
                            "seed": args.seed, "floor_height_m": cfg.floor_height_m, "env_overrides": overrides,
                            "from_start": args.from_start},
               "sets": records}
    print(f"wrote {_report.write_result(args.name, payload)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
