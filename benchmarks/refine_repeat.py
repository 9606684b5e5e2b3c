"""Does a refine repeat itself? Refine one set several times in one process and compare the runs bit for bit.

    python benchmarks/refine_repeat.py --checkpoint assets/default_policy.pt --set shared=DATA/mdm_dance,DATA/mdm_text \
        --device cuda --repeats 3 --tf32-alternate --name refine_repeat_h100

Every run refines the same clips with the same policy, seed and batch (``pipeline.refine.refine_motions``, as
``morph-warp refine`` does). With ``--tf32-alternate`` the odd-numbered runs turn torch's TF32 matrix products on
first (``Policy.act`` should ignore it, so they should differ from the others no more than two plain runs do).
On CPU the runs should be identical; on a GPU MuJoCo Warp's kernels number contacts and constraint rows with
atomic counters, so they are not (benchmarks/RESULTS.md).

Prints per run the accepted count and how many clips' simulated body transforms equal the first run's bit for bit,
and the largest difference in a clip's MPJPE to the input; writes ``benchmarks/results/<--name>.json``.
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


def compare_runs(first, other) -> dict:
    """How a refine result ``other`` differs from ``first`` (same clips in the same order): clips whose simulated
    body transforms are bit-equal, the largest |MPJPE difference| over clips (mm), clips whose verdict differs."""
    equal = sum(int(a.body_q.shape == b.body_q.shape and np.array_equal(a.body_q, b.body_q))
                for a, b in zip(first.simulated, other.simulated))
    diffs = [abs(float(a.mpjpe_mm) - float(b.mpjpe_mm)) for a, b in zip(first.clips, other.clips)]
    flipped = [a.name for a, b in zip(first.clips, other.clips) if a.accepted != b.accepted]
    return {"bit_equal_clips": equal, "max_mpjpe_diff_mm": max(diffs) if diffs else 0.0, "verdict_changed": flipped}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default=None, help="policy file (default: the bundled policy)")
    _report.add_set_argument(ap)
    ap.add_argument("--repeats", type=int, default=3, help="refines of each set (default 3)")
    ap.add_argument("--tf32-alternate", action="store_true",
                    help="turn torch's TF32 matrix products on before the odd-numbered runs (off before the others)")
    ap.add_argument("--device", default="cpu", help="simulation and policy device (default cpu)")
    ap.add_argument("--batch", type=int, default=None, help="parallel worlds (default: refine's default for the device)")
    ap.add_argument("--seed", type=int, default=0, help="refine's seed (default 0)")
    ap.add_argument("--name", default="refine_repeat", help="results file benchmarks/results/NAME.json")
    args = ap.parse_args()
    if args.repeats < 2:
        ap.error("--repeats must be at least 2")

    import torch
    import warp as wp

    from morph_warp.cli.common import expand_inputs
    from morph_warp.pipeline.policy import bundled_checkpoint, load_policy
    from morph_warp.pipeline.refine import read_inputs, refine_motions

    wp.config.log_level = wp.LOG_WARNING
    policy = load_policy(args.checkpoint or bundled_checkpoint(), device=args.device)
    rows, records = [], []
    tf32_before = torch.backends.cuda.matmul.allow_tf32
    for set_name, paths in args.set:
        clips = read_inputs(expand_inputs(paths))
        results, runs = [], []
        for r in range(args.repeats):
            tf32 = bool(args.tf32_alternate and r % 2 == 1)
            torch.backends.cuda.matmul.allow_tf32 = tf32
            results.append(refine_motions(clips, policy, device=args.device, batch=args.batch, seed=args.seed))
            res = results[-1]
            run = {"run": r, "tf32": tf32, "accepted": sum(int(c.accepted) for c in res.clips),
                   **compare_runs(results[0], res),
                   "per_clip": {c.name: [int(c.accepted), round(float(c.mpjpe_mm), 3)] for c in res.clips}}
            runs.append(run)
            rows.append([set_name, r, "on" if tf32 else "off", run["accepted"], f"{run['bit_equal_clips']}/{len(clips)}",
                         run["max_mpjpe_diff_mm"], ", ".join(run["verdict_changed"]) or "-"])
        records.append({"set": set_name, "paths": [Path(x).name for x in paths], "clips": len(clips), "runs": runs})
    torch.backends.cuda.matmul.allow_tf32 = tf32_before
    _report.print_table(["set", "run", "TF32", "accepted", "bit-equal to run 0", "max MPJPE diff mm",
                         "verdict changed"], rows)
    payload = {"benchmark": "refine_repeat", **_report.environment(args.device),
               "settings": {"checkpoint": Path(args.checkpoint).name if args.checkpoint else "bundled",
                            "repeats": args.repeats, "tf32_alternate": args.tf32_alternate, "batch": args.batch,
                            "seed": args.seed},
               "results": records}
    print(f"wrote {_report.write_result(args.name, payload)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
