"""Why do clips fall in their first second? Refine a set with one change to the reference at a time.

    python benchmarks/start_probe.py --set shared=DATA/mdm_dance,DATA/mdm_text \
        --float-window 0.5 0.25 --first-velocity-scale 0.5 0 --name start_probe_shared_cpu

Each variant refines the set once (``pipeline.refine.refine_motions``, one pass, no retries, one process) with the
policy (``--checkpoint``, default the bundled one) and one change:
- ``--float-window S``: the env's ``float_window_s`` instead of the policy's (``sim.reference.ground_offsets``: a frame
  whose humanoid is in the air for the whole window of S seconds around it is lowered to the floor), so shorter
  windows take out shorter hovering;
- ``--first-velocity-scale X``: the reference's body and joint velocities of frame 0, which the reset state at frame
  0 takes, times X (0: the clip starts from rest in its first pose).
The first variant is the policy as saved. Prints per variant the accepted count, the accepted clips' MPJPE and
Penetrate and each clip's verdict with the policy steps it survived; writes ``benchmarks/results/<--name>.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import _report  # noqa: E402

VELOCITY_ARRAYS = ("body_vel", "body_angvel", "joint_qd")
"""the per-frame arrays of ``sim.reference.prepare_clip`` that hold velocities"""


def scaled_first_velocities(arrays: dict, scale: float) -> dict:
    """A copy of one clip's reference arrays (``sim.reference.prepare_clip``) with frame 0's velocities times
    ``scale``; the other frames and arrays as given."""
    out = dict(arrays)
    for key in VELOCITY_ARRAYS:
        out[key] = arrays[key].copy()
        out[key][0] *= scale
    return out


def _refine_variant(motions, policy, float_window: float | None, velocity_scale: float):
    """``refine_motions`` of ``motions`` with the policy's env ``float_window_s`` replaced (None: as saved) and the
    first frame's reference velocities scaled (refine's own ``prepare_reference``, wrapped for this call)."""
    from morph_warp.pipeline import refine

    if float_window is not None:
        policy = dataclasses.replace(policy, env_config=dataclasses.replace(policy.env_config, float_window_s=float_window))
    prepare = refine.prepare_reference

    def prepare_scaled(motion, max_tilt_deg, control_hz):
        pre, arrays = prepare(motion, max_tilt_deg, control_hz)
        return pre, scaled_first_velocities(arrays, velocity_scale)

    if velocity_scale != 1.0:
        refine.prepare_reference = prepare_scaled  # workers=1: refine prepares in this process
    try:
        return refine.refine_motions(motions, policy, device="cpu", workers=1)
    finally:
        refine.prepare_reference = prepare


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default=None, help="policy (default: the bundled assets/default_policy.pt)")
    _report.add_set_argument(ap)
    ap.add_argument("--float-window", type=float, nargs="*", default=[], metavar="S",
                    help="variants with the env's float_window_s set to S seconds (>= 0)")
    ap.add_argument("--first-velocity-scale", type=float, nargs="*", default=[], metavar="X",
                    help="variants with frame 0's reference velocities times X (>= 0)")
    ap.add_argument("--name", default="start_probe", help="results file benchmarks/results/NAME.json")
    args = ap.parse_args()
    if any(not s >= 0 for s in args.float_window + args.first_velocity_scale):
        ap.error("--float-window and --first-velocity-scale take values >= 0")

    import warp as wp

    from morph_warp.cli.common import expand_inputs
    from morph_warp.pipeline.policy import bundled_checkpoint, load_policy
    from morph_warp.pipeline.refine import read_inputs, summarize

    wp.config.log_level = wp.LOG_WARNING
    checkpoint = args.checkpoint or bundled_checkpoint()
    policy = load_policy(checkpoint)
    variants = [("as saved", None, 1.0)]
    variants += [(f"float_window_s {s:g}", s, 1.0) for s in args.float_window]
    variants += [(f"first velocities x{x:g}", None, x) for x in args.first_velocity_scale]
    rows, records = [], []
    for set_name, paths in args.set:
        motions = read_inputs(expand_inputs(paths))
        for label, window, scale in variants:
            result = _refine_variant(motions, policy, window, scale)
            s = summarize(result.clips, result.tau_m)
            per_clip = {c.name: {"accepted": bool(c.accepted), "failed": bool(c.failed), "mpjpe_mm": round(float(c.mpjpe_mm), 1),
                                 "steps_survived": int(sim.body_q.shape[0])}
                        for c, sim in zip(result.clips, result.simulated)}
            records.append({"set": set_name, "paths": paths, "variant": label, "float_window_s": window,
                            "first_velocity_scale": scale, "accepted": s["accepted"], "clips": s["clips"],
                            "mpjpe_mm_accepted": s["mpjpe_mm_accepted"],
                            "penetrate_mm_accepted": s["refined_accepted"]["penetrate_mm"], "per_clip": per_clip})
            rows.append([set_name, label, f"{s['accepted']} / {s['clips']}", s["mpjpe_mm_accepted"],
                         s["refined_accepted"]["penetrate_mm"]])
            print(f"{set_name}, {label}: " + ", ".join(f"{n} {'Y' if v['accepted'] else '-'}{v['steps_survived']}"
                                                         for n, v in per_clip.items()), flush=True)
    _report.print_table(["set", "variant", "accepted", "MPJPE of accepted mm", "Penetrate of accepted mm"], rows)
    payload = {"benchmark": "start_probe", **_report.environment("cpu"),
               "settings": {"checkpoint": Path(checkpoint).name, "policy_float_window_s": policy.env_config.float_window_s},
               "results": records}
    print(f"wrote {_report.write_result(args.name, payload)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
