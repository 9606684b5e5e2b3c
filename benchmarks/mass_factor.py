"""The humanoid's mass matrix factorised by MuJoCo Warp's sparse LDL or by one dense tile Cholesky
(``EnvConfig.dense_mass_factor``), side by side: what refine gives and what a step costs under each.

    python benchmarks/mass_factor.py --checkpoint assets/default_policy.pt --motions data/mdm_dance data/mdm_text \
        --device cpu --name mass_factor_shared_cpu

For each factorisation (sparse first, then dense, on one policy and one set of clips):
- ``pipeline.refine.refine_motions`` of all clips (one pass, the real code path): accepted clips, MPJPE of the
  accepted, their refined Penetrate / Float / Skate, the simulate stage's seconds, and per clip how far the dense
  run's refined body origins are from the sparse run's (mean over frames and bodies, mm: the two factorisations
  differ by float rounding, which a long simulation can grow);
- ``solver_tolerance.rollout_load``: every clip from frame 0 with the policy's mean action, one world a clip, for
  at most ``--steps`` policy steps: ms a step on this device, solver iterations and constraint rows.

On a GPU ``benchmarks/step_profile.py`` shows where an env step's time goes by kernel. Writes
``benchmarks/results/<--name>.json`` and prints a table.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _report  # noqa: E402
from _mass_factor_choice import with_mass_factor  # noqa: E402
from solver_tolerance import refine_arm, refined_metric  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", default="assets/default_policy.pt",
                    help="policy checkpoint (training checkpoint or exported policy; default the bundled one)")
    ap.add_argument("--motions", nargs="+", required=True, help="motion files or directories")
    ap.add_argument("--device", default="cpu", help="simulation and policy device (default cpu)")
    ap.add_argument("--batch", type=int, default=None, help="refine's parallel worlds (default: refine's default)")
    ap.add_argument("--steps", type=int, default=300, help="most policy steps of each load rollout (default 300)")
    ap.add_argument("--name", default="mass_factor", help="results file benchmarks/results/NAME.json")
    args = ap.parse_args(argv)

    import warp as wp

    from morph_warp.cli.common import expand_inputs
    from morph_warp.pipeline.policy import load_policy
    from morph_warp.pipeline.refine import read_inputs

    wp.config.log_level = wp.LOG_WARNING
    motions = read_inputs(expand_inputs(args.motions))
    base_policy = load_policy(args.checkpoint, device=args.device)
    arms, baseline = [], None
    for dense in (False, True):
        record, joints = refine_arm(motions, with_mass_factor(base_policy, dense), args.device, args.batch, args.steps,
                                    baseline)
        baseline = joints if baseline is None else baseline
        arms.append({"dense_mass_factor": dense, **record})

    rows = []
    for arm in arms:
        s, ld, clips = arm["summary"], arm["load"], arm["per_clip"].values()
        rows.append(["dense tile Cholesky" if arm["dense_mass_factor"] else "sparse LDL", f"{s['accepted']}/{s['clips']}",
                     "-" if s.get("mpjpe_mm_accepted") is None else f"{s['mpjpe_mm_accepted']:.1f}",
                     refined_metric(s, "penetrate_mm"), refined_metric(s, "float_mm"), refined_metric(s, "skate_mm"),
                     f"{sum(c['drift_mm'] for c in clips) / len(clips):.1f}", f"{arm['simulate_s']:.1f}",
                     f"{ld['ms_per_step']:.1f}", f"{ld['solver_iterations_max_per_step']:.2f}"])
    _report.print_table(["mass matrix", "accepted", "MPJPE mm (accepted)", "Penetrate mm (accepted)",
                         "Float mm (accepted)", "Skate mm (accepted)", "drift from sparse, mm", "simulate s",
                         "ms / step (load rollout)", "solver its, slowest world"], rows)
    print(f"simulate stage, sparse / dense: {arms[0]['simulate_s'] / arms[1]['simulate_s']:.2f}x; "
          f"load rollout's step: {arms[0]['load']['ms_per_step'] / arms[1]['load']['ms_per_step']:.2f}x")
    payload = {"benchmark": "mass_factor", **_report.environment(args.device), "checkpoint": Path(args.checkpoint).name,
               "clips": len(motions), "arms": arms}
    print("wrote", _report.write_result(args.name, payload))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
