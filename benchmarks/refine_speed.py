"""Speed of `morph-warp refine` on a large batch (issue 6 target: >= 2,000x real time for 1,000 ten-second
clips on one H100).

    python benchmarks/refine_speed.py --checkpoint assets/default_policy.pt --device cuda --count 1000 --batch 1000

Generates ``--count`` procedural clips of ``--seconds`` (``--artifacts random``, the code path of
`morph-warp generate`) into a temporary directory, reads them back, refines a few first (kernel
compile and graph capture are not timed), then refines all of them in one call of
``pipeline.refine.refine_motions`` with ``--batch`` parallel worlds and times its stages: prepare
(preprocess + input metrics, CPU), env build, simulate (physics + policy), metrics (resampling,
MPJPE, selection, output metrics, CPU). Real-time factor = seconds of motion / wall seconds, for the
simulation alone and for the whole call. Writes ``benchmarks/results/<--name>.json``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import _report  # noqa: E402

TARGET_FACTOR = 2000.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", required=True, help="policy checkpoint (training checkpoint or exported policy)")
    ap.add_argument("--device", default="cuda", help="simulation and policy device (default cuda)")
    ap.add_argument("--count", type=int, default=1000, help="clips (default 1000)")
    ap.add_argument("--seconds", type=float, default=10.0, help="seconds per clip (default 10)")
    ap.add_argument("--batch", type=int, default=1000, help="parallel worlds (default 1000)")
    ap.add_argument("--workers", type=int, default=8, help="processes generating the clips (default 8)")
    ap.add_argument("--refine-workers", type=int, default=None,
                    help="processes for refine's per-clip host stages (default: refine's own, min(CPUs, 8))")
    ap.add_argument("--chunk-seconds", type=float, default=20.0,
                    help="refine's --chunk-seconds (default 20: 10 s clips run whole). Shorter chunks put more worlds in "
                         "parallel (give --batch >= the chunk count) and take fewer sequential steps: the simulation is latency-bound at 1,000 worlds")
    ap.add_argument("--chunk-overlap-seconds", type=float, default=2.0, help="refine's --chunk-overlap-seconds (default 2)")
    ap.add_argument("--name", default="refine_speed", help="results file benchmarks/results/NAME.json")
    args = ap.parse_args(argv)

    from morph_warp.motion.procedural.dataset import SetConfig, generate_set
    from morph_warp.pipeline.policy import load_policy
    from morph_warp.pipeline.refine import read_inputs, refine_motions

    policy = load_policy(args.checkpoint, device=args.device)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        generate_set(SetConfig(out=Path(tmp), count=args.count, seconds=args.seconds, artifacts="random"),
                     workers=args.workers)
        gen_s = time.perf_counter() - t0
        motions = read_inputs(sorted((Path(tmp) / "clips").glob("*.npz")))
    motion_s = sum(m.duration for m in motions)
    refine_motions(motions[:8], policy, device=args.device, batch=8)  # compile, capture
    t0 = time.perf_counter()
    result = refine_motions(motions, policy, device=args.device, batch=args.batch, workers=args.refine_workers,
                            chunk_s=args.chunk_seconds, chunk_overlap_s=args.chunk_overlap_seconds)
    wall = time.perf_counter() - t0
    tm = result.timings
    summary = result.summary()
    workers = result.stats["workers"]
    host = f"{workers} process" + ("es" if workers > 1 else "")
    rows = [(f"prepare ({host})", tm["prepare_s"]), ("env build", tm["env_build_s"]), ("simulate", tm["simulate_s"]),
            (f"metrics + selection ({host})", tm["metrics_s"]), ("whole refine call", wall)]
    print(f"{len(motions)} clips, {motion_s:.0f} s of motion, {result.stats['units']} simulated units in "
          f"{result.stats['worlds']} worlds (batch {args.batch}), {_report.card_name(args.device)}")
    print(_report.format_table(["stage", "seconds", "x real time"],
                               [[name, s, f"{motion_s / s:,.0f}" if s > 0 else "-"] for name, s in rows]))
    sim_factor, total_factor = motion_s / tm["simulate_s"], motion_s / wall
    print(f"simulation {sim_factor:,.0f}x real time, whole call {total_factor:,.0f}x "
          f"(target >= {TARGET_FACTOR:,.0f}x); IFR {summary.get('ifr')}")
    _report.write_result(args.name, {
        "benchmark": "refine_speed", **_report.environment(args.device), "clips": len(motions), "motion_s": motion_s,
        "batch": args.batch, "refine_workers": result.stats["workers"], "chunk_s": args.chunk_seconds,
        "chunk_overlap_s": args.chunk_overlap_seconds, "units": result.stats["units"], "worlds": result.stats["worlds"], "generate_s": gen_s, "timings_s": dict(tm, whole_call_s=wall),
        "simulation_x_realtime": sim_factor, "whole_call_x_realtime": total_factor, "target_x_realtime": TARGET_FACTOR,
        "summary": summary})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
