"""Training's periodic evaluation, a new env each time against one env kept (``pipeline.evaluate.ClipEvaluator``).

    python benchmarks/eval_reuse.py --checkpoint assets/default_policy.pt --motions data/mdm_dance data/mdm_text --device cuda

Evaluates the clips (every clip from frame 0, mean actions, ``--batch`` worlds as training's 4,096) ``--repeats``
times with ``evaluate_clips`` (a new env each call: the code of before) and ``--repeats`` times with one
``ClipEvaluator`` (its first call builds the env), side by side in one process after a warm-up call that loads every
kernel, and checks that every call gives the same results: on CPU bit for bit (exit 1 otherwise); on a GPU the
physics sums in no fixed order, so two new envs differ too, and the spread of the completed share and MPJPE over
each kind's calls is reported instead. Prints a table and writes
``benchmarks/results/<--name>.json`` (default ``eval_reuse``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import _report  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", required=True, help="policy checkpoint (training checkpoint or exported policy)")
    ap.add_argument("--motions", nargs="+", required=True, help="motion files or directories")
    ap.add_argument("--device", default="cpu", help="simulation and policy device (default cpu)")
    ap.add_argument("--batch", type=int, default=4096, help="parallel worlds at most (default 4096, as training)")
    ap.add_argument("--repeats", type=int, default=3, help="evaluations of each kind (default 3)")
    ap.add_argument("--name", default="eval_reuse", help="result file name (default eval_reuse)")
    args = ap.parse_args(argv)
    if args.repeats < 2:
        ap.error("--repeats must be >= 2")

    import torch

    from morph_warp.cli.common import expand_inputs
    from morph_warp.pipeline.evaluate import ClipEvaluator, evaluate_clips
    from morph_warp.pipeline.policy import load_policy
    from morph_warp.pipeline.train import load_motions
    from morph_warp.sim.reference import build_reference

    policy = load_policy(args.checkpoint, device=args.device)
    reference = build_reference(load_motions(expand_inputs(args.motions), max_tilt_deg=policy.max_tilt_deg),
                                policy.env_config.control_hz)

    def timed(fn):
        if args.device.startswith("cuda"):
            torch.cuda.synchronize()
        t = time.perf_counter()
        out = fn()
        if args.device.startswith("cuda"):
            torch.cuda.synchronize()
        return out, time.perf_counter() - t

    expected, warm_s = timed(lambda: evaluate_clips(reference, policy, device=args.device, batch=args.batch))
    fresh, kept = [], []
    evaluator = ClipEvaluator(reference, device=args.device, batch=args.batch)
    for _ in range(args.repeats):  # interleaved, so that drift of the machine hits both alike
        fresh.append(timed(lambda: evaluate_clips(reference, policy, device=args.device, batch=args.batch)))
        kept.append(timed(lambda: evaluator(policy)))
    same = all(r == expected for r, _ in fresh + kept)

    def spread(results, key):
        values = [r[key] for r, _ in results]
        return max(values) - min(values)

    spreads = {f"{kind}_{key}_spread": spread(res, f"eval/{key}") for kind, res in (("new_env", fresh), ("kept_env", kept))
               for key in ("completed", "mpjpe_mm")}
    rows = [[i + 1, f, k] for i, ((_, f), (_, k)) in enumerate(zip(fresh, kept))]
    _report.print_table(["call", "new env s", "kept env s"], rows)
    later_fresh = sum(s for _, s in fresh[1:]) / (len(fresh) - 1)
    later_kept = sum(s for _, s in kept[1:]) / (len(kept) - 1)
    print(f"calls 2..{args.repeats}: new env {later_fresh:.3f} s, kept env {later_kept:.3f} s "
          f"({later_kept / later_fresh:.2f}x); identical results: {same}; spreads {spreads}")
    payload = {**_report.environment(args.device), "device": args.device, "clips": reference.clip_count,
               "worlds": min(args.batch, reference.clip_count), "warm_up_s": warm_s,
               "new_env_s": [s for _, s in fresh], "kept_env_s": [s for _, s in kept],
               "later_mean_new_env_s": later_fresh, "later_mean_kept_env_s": later_kept, "identical_results": same, **spreads,
               "completed": expected["eval/completed"], "mpjpe_mm": expected["eval/mpjpe_mm"]}
    print(f"wrote {_report.write_result(args.name, payload)}")
    return 0 if same or args.device.startswith("cuda") else 1


if __name__ == "__main__":
    sys.exit(main())
