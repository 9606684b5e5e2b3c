"""How much of a policy's acceptance count on a set is rounding? Refine each set as given and moved rigidly.

    python benchmarks/acceptance_spread.py --checkpoint bundled=assets/default_policy.pt --checkpoint new=OUT/best_policy.pt \
        --set shared=DATA/mdm_dance,DATA/mdm_text --repeats 4 --device cpu --name acceptance_spread_shared

Each repeat r >= 1 turns every clip of a set about the vertical through its first root position by a random angle
and shifts it along the floor by up to ``--shift-m`` metres (one draw per clip and repeat, from ``--seed``), then
refines the set with ``pipeline.refine.refine_motions``, as ``morph-warp refine`` does. The floor is level and
unbounded and the policy observes in its heading frame, so a moved clip is the same task for the physics; only the
rounding differs. Repeat 0 is the set as given. On the GPU the other worlds of a batch and TF32 alone changed which
shared clips one policy completed (5 to 8 of 14, benchmarks/RESULTS.md); on CPU a clip's outcome does not depend on
the batch, and this gives CPU comparisons of two policies the spread that a single refine hides.

Prints, per policy and set, the accepted count of every repeat with its mean and range, and the clips whose verdict
changed between repeats; writes ``benchmarks/results/<--name>.json`` (per clip: the verdict and MPJPE of every repeat).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import _report  # noqa: E402


def moved_rigidly(motion, angle: float, shift_xy):
    """``motion`` turned by ``angle`` radians about the vertical through its first root position, then shifted by
    ``shift_xy`` (2,) metres along the floor (Z-up metres in and out): ``pipeline.retry.FloorMove``, as refine's
    retries move a clip."""
    from morph_warp.pipeline.retry import FloorMove

    return FloorMove.about_start(motion, angle, shift_xy).motion(motion)


def moved_sets(motions, repeats: int, shift_m: float, seed: int) -> list[list]:
    """[the clips as given, then ``repeats`` rigidly moved copies of them]: angles uniform in [-pi, pi), shifts
    uniform in [-shift_m, shift_m] on each floor axis."""
    rng = np.random.default_rng(seed)
    sets = [list(motions)]
    for _ in range(repeats):
        sets.append([moved_rigidly(m, rng.uniform(-np.pi, np.pi), rng.uniform(-shift_m, shift_m, 2)) for m in motions])
    return sets


def spread(verdicts: list[list[bool]]) -> dict:
    """Summary of accepted flags, one list per repeat (same clip order): counts per repeat, mean, min, max."""
    counts = [int(sum(v)) for v in verdicts]
    return {"accepted_per_repeat": counts, "mean": float(np.mean(counts)), "min": min(counts), "max": max(counts)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", action="append", required=True, type=_report.named_path, metavar="NAME=PATH",
                    help="a policy (training checkpoint or exported policy), named for the table (repeatable)")
    _report.add_set_argument(ap)
    ap.add_argument("--repeats", type=int, default=4, help="rigidly moved copies of each set besides the set as given (default 4)")
    ap.add_argument("--shift-m", type=float, default=1.0, help="largest shift along each floor axis, metres (default 1)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the turns and shifts (default 0)")
    ap.add_argument("--device", default="cpu", help="simulation and policy device (default cpu)")
    ap.add_argument("--batch", type=int, default=None, help="parallel worlds (default: refine's default for the device)")
    ap.add_argument("--name", default="acceptance_spread", help="results file benchmarks/results/NAME.json")
    args = ap.parse_args()
    if args.repeats < 1:
        ap.error("--repeats must be at least 1")
    if not args.shift_m >= 0:
        ap.error("--shift-m must be >= 0")

    import warp as wp

    from morph_warp.cli.common import expand_inputs
    from morph_warp.pipeline.policy import load_policy
    from morph_warp.pipeline.refine import read_inputs, refine_motions

    wp.config.log_level = wp.LOG_WARNING
    policies = [(name, load_policy(path, device=args.device)) for name, path in args.checkpoint]
    rows, records = [], []
    for set_name, paths in args.set:
        variants = moved_sets(read_inputs(expand_inputs(paths)), args.repeats, args.shift_m, args.seed)
        names = [m.name for m in variants[0]]
        for policy_name, policy in policies:
            results = [refine_motions(clips, policy, device=args.device, batch=args.batch) for clips in variants]
            verdicts = [[c.accepted for c in r.clips] for r in results]
            summary = spread(verdicts)
            changed = [n for i, n in enumerate(names) if len({v[i] for v in verdicts}) > 1]
            per_clip = {n: {"accepted": [bool(v[i]) for v in verdicts],
                            "mpjpe_mm": [round(float(r.clips[i].mpjpe_mm), 1) for r in results]}
                        for i, n in enumerate(names)}
            records.append({"policy": policy_name, "set": set_name, "paths": paths, "clips": len(names), **summary,
                            "changed": changed, "per_clip": per_clip})
            rows.append([policy_name, set_name, len(names), " ".join(map(str, summary["accepted_per_repeat"])),
                         summary["mean"], f"{summary['min']}-{summary['max']}", ", ".join(changed) or "-"])
    _report.print_table(["policy", "set", "clips", "accepted per repeat (first: as given)", "mean", "range",
                         "clips whose verdict changed"], rows)
    payload = {"benchmark": "acceptance_spread", **_report.environment(args.device),
               "settings": {"checkpoints": {n: Path(p).name for n, p in args.checkpoint}, "repeats": args.repeats,
                            "shift_m": args.shift_m, "seed": args.seed, "batch": args.batch},
               "results": records}
    print(f"wrote {_report.write_result(args.name, payload)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
